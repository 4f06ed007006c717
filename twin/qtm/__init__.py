"""The stand-in for Qualisys Track Manager: a QTM real-time protocol server (``twin serve``).

``protocol`` (packet framing), ``components`` (data components), ``commands`` / ``queries`` /
``control`` (the RT commands), ``params`` (``GetParameters`` XML), ``state`` (the measurement),
``markers`` (simulated 3D markers), ``export`` (``Save``), ``connection`` (one client),
``server`` (the asyncio server). It knows nothing of the simulator: ``twin serve`` feeds it poses.
"""
