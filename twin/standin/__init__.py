"""What replaces the lab in a dry-run: ``twin serve`` (the twin's plant paced to a clock - the
wall clock, or a ``twin.clock.VirtualClock`` in tests - behind the QTM stand-in and a robot
endpoint), the robot servers (Python, and the robot's own C server on
its shim) and ``twin dryrun`` (serve + the real lab runner on loopback, against the offline run).
"""
