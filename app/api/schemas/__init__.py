"""Request (``XCreate``) and public (``XPublic``) schemas of the REST API (pydantic v2), by document:
geometry, session, actuator and calibration (``documents``), the Result (``results``), operations on
a calibration or actuator (``operations``), live campaigns (``campaigns``). Units: mm and deg."""
