"""The arrays of fields.bp by name (output.py writes them, results.py reads them); needs no DOLFINx."""

#: the Kirchhoff stress components in the order tau_n stores them, as named in fields.bp
STRESS_NAMES = ("tau_rr", "tau_zz", "tau_thetatheta", "tau_rz")
#: every Function of fields.bp, in the order written
FIELD_NAMES = ("displacement", *STRESS_NAMES, "tau1", "eps1", "stiffened", "body", "contact_pressure",
               "element_quality", "stability_mode")
#: the value of ``body`` per shell
BODY_IDS = {"blastocyst": 0.0, "zona": 1.0}
