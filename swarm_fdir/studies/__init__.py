"""Studies apart from running: campaign definition, scoring, and the run and campaign reports."""
