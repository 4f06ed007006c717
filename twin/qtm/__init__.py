"""The stand-in for Qualisys Track Manager: a QTM real-time protocol server (``twin serve``).

``protocol`` (packet framing), ``components`` (data components), ``commands`` / ``queries`` /
``control`` (the RT commands), ``params`` (``GetParameters`` XML), ``state`` (the measurement),
``markers`` (simulated 3D markers), ``pose_noise`` (six-axis 6D noise), ``settings``
(``SetParameters``), ``export`` (``Save``, the C3D file), ``discovery`` (UDP 22226), ``identity``
(the QTM version reported), ``connection`` (one client), ``server`` (the asyncio server). It knows
nothing of the simulator: ``twin serve`` feeds it poses.
"""
