"""Operator assistance: what the twin tells the assistance about the machine
at its present cable length and luff: the swing modes over the operating
range (grabtwin.assist.mode_survey, ``grabtwin modes``) and the grab's swing
read from the pressures and joints, the soft sensor
(grabtwin.assist.estimator, ``grabtwin estimate``, and in ``grabtwin live``)."""
