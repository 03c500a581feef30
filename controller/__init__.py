"""The autopilot side: control laws (pure numpy), formation, avoidance, and the MAVLink process around them."""
