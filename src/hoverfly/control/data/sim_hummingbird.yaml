# Fitted by: hoverfly sysid --seed 0 --duration 60 (60 s excitation flight, simulated Hummingbird)
format: hoverfly-linear-model
version: 1
description: 'sysid: eq. 1 (pitch, roll, thrust) and eq. 2 (yaw) on the delay/lag-compensated
  command'
axes:
  pitch:
    k: 9.89737187013026
    b: 0.003969425322973656
    k2: 0.0
    k_stderr: 0.05642132668210714
    b_stderr: 0.004081255488802509
    k2_stderr: 0.0
    residual_std: 0.09732569224713576
    delay_s: 0.017200000000000003
    lag_s: 0.07112000000000002
    lag_order: 2
  roll:
    k: -9.720137165692746
    b: -8.056414978689289e-06
    k2: 0.0
    k_stderr: 0.046244511858159566
    b_stderr: 0.0024646940537193687
    k2_stderr: 0.0
    residual_std: 0.09123863065904499
    delay_s: 0.02104
    lag_s: 0.06816000000000001
    lag_order: 2
  thrust:
    k: 19.434294751482078
    b: -9.73589234242314
    k2: 0.0
    k_stderr: 0.06259309505462536
    b_stderr: 0.03140846298931005
    k2_stderr: 0.0
    residual_std: 0.08803964739894923
    delay_s: 0.021400000000000002
    lag_s: 0.03672000000000001
    lag_order: 1
  yaw:
    k: 9.970042931889108
    b: -8.831479491165853e-05
    k2: -9.96050048295963
    k_stderr: 0.019395531739767297
    b_stderr: 0.001276015329801462
    k2_stderr: 0.023353225981962145
    residual_std: 0.18861480513808587
    delay_s: 0.0198
    lag_s: 0.0
    lag_order: 0
