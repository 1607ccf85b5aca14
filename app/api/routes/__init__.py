"""One router per resource of the `/v1` API (actuators, sessions, calibrations, campaigns, presets), the
health and metrics endpoints, and the operator pages (`ui`)."""
