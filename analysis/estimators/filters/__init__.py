"""The registered estimators, one module each: its :class:`~analysis.estimators.entry.Estimator`
(``ENTRY``), its offline rerun over a flight's inputs, its knobs and parameter names.
:mod:`analysis.estimators.registry` registers them."""
