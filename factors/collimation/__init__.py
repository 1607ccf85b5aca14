"""Collimation models: the pose that collimates the beam at elevation and temperature, fitted from wavefront-sensor
data (:mod:`.data`, :mod:`.fit`, :mod:`.model`), and the command table it makes with a calibrated actuator
(:mod:`.table`); :mod:`.simulate` draws data with a known truth (docs/collimation.md)."""
