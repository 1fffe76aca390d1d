"""designer: the symbolic CACC model and the design space of SMO attack detectors.

Layer 1 of platoon-smo (designer -> proofs -> codegen -> simulation -> reports).
"""
