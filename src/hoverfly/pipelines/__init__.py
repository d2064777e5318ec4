"""What each CLI command does, as library functions that write run folders."""
