"""Use cases shared by the CLI and the REST service (``use_cases``), the live-campaign document
(``campaigns``), model exports (``export``) and a calibration's stored summary (``summary``)."""
