"""The paper's reproduction: its scenarios, claims and tables, the HTML report, and the
calibration of the parameters the paper leaves unknown. Imports the core and ``studies``."""
