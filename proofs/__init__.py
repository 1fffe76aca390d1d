"""proofs: machine-checked verdicts on the formal claims of Keijzer & Ferrari, with errata.

Layer 2 of platoon-smo: it knows designer/, never codegen/.
"""
