"""platoon_smo: SMO cyber-attack detectors for CACC platoons (Keijzer & Ferrari), machine-checked.

Placeholder facade; filled in below.
"""
