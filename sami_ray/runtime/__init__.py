"""The runtime: a pure schedule, dispatcher, reporter and session, run on Ray actors (``actors.py``,
``driver.py``: the only modules that import Ray) or in one process (``local.py``)."""
