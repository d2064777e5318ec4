"""The ground station (paper §6.1: the operator watches the map grow and clicks goals on it).

:mod:`~hoverfly.station.protocol` is the one protocol between a vehicle and the station (typed,
versioned messages as JSON); :mod:`~hoverfly.station.link` the simulated vehicle's side of it (a
mission flying in its own thread, telemetry through a bounded queue that drops when full);
:mod:`~hoverfly.station.state` what the station holds for (re)connecting browsers and how it checks a
goal; :mod:`~hoverfly.station.server` the aiohttp server and its WebSockets; ``static/`` the page (plain
HTML, CSS and JavaScript, no build step); :mod:`~hoverfly.station.app` ``hoverfly station``.
See docs/station.md.
"""
