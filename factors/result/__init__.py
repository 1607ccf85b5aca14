"""The calibration Result document (typed, ``to_dict``/``from_dict``), re-registration of a moved
tracker with the model fixed, and held-out validation. Units: mm and deg in documents."""
