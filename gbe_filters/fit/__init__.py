"""The offline fit: from a plant's energies to the model's prior (paper Section IV.B, Fig. 3 S1-S5).

- :mod:`.sampling` -- Latin hypercube designs over the training ranges.
- :mod:`.kriging` -- stochastic Kriging of one environment set (eq 6, 17-20).
- :mod:`.training` -- the fit S1-S5: theta0 and its covariance, the online estimators' prior.
- :mod:`.fastsim_plant` -- FASTSim 3.1 as a plant (the ``[fastsim]`` extra).
- :mod:`.validation`, :mod:`.plots` -- validation against the plant (Section V.A-B) and its figures.
"""
