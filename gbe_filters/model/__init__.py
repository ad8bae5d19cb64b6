"""The model: what a vehicle spends per unit distance, and the files that hold it.

- :mod:`.physics` -- the paper's physics baseline (Section II, eq 1-5, 11, 21).
- :mod:`.vehicle`, :mod:`.vehicle_file` -- the vehicle and its TOML files/presets;
  :mod:`.battery`, :mod:`.hvac`, :mod:`.regen` -- its drivetrain, devices and regeneration link.
- :mod:`.environment`, :mod:`.wind`, :mod:`.inputs` -- the environment as a user gives it, and its checks.
- :mod:`.parameters` -- the 21 sub-parameters of Table III, the wind regimes, the link corrections.
- :mod:`.greybox` -- the grey-box model (eq 10, 12), :class:`~gbe_filters.model.greybox.GreyBoxModel`.
- :mod:`.trace`, :mod:`.segment` -- trace-integrated regressors and the unit-distance segment.
- :mod:`.modelfile` -- the model file (JSON, versioned schema).
"""
