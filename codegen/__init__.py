"""codegen: CasADi-generated C observer and detector, and the layers above it.

Layers inside this package (each knows itself and the ones below, never above):
codegen (observer.py, bundle.py, reference.py, binding.py) -> platoon_smo.simulation
-> platoon_smo.attack -> platoon_smo.report / platoon_smo.cli (the top: the console script).
"""
