"""grabtwin: digital twin of a diaphragm-wall hydraulic grab."""
