"""Twin versus lab: replay a lab run in the twin (``replay``) and fit the twin to lab runs
(``calibrate``)."""
