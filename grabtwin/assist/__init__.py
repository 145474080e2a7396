"""Operator assistance: what the twin can tell the operator about the machine
at its present cable length and luff (the swing modes over the operating
range: grabtwin.assist.mode_survey, ``grabtwin modes``)."""
