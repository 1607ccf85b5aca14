"""Live campaigns (docs/live-campaign.md): the update after each measurement, the predicted accuracy,
the next poses, the stop rule, and the closed loop with the simulator. Not a stage of ``calibrate``."""
