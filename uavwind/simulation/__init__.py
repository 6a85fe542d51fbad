"""One flight: a config normalized into a ``Problem``, and the closed loop flown as init + scan(step)."""
