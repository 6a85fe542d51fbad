"""The aircraft and its closed loop, normalized: units, aircraft, dynamics, tracking, sensors.

Below guidance in the layers: nothing here knows a strategy or a config.
"""
