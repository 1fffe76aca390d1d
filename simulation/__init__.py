"""platoon_smo.simulation: closed-loop simulations of Sec. VI with the generated C observer in the loop.

Layer 4 of platoon-smo (it knows designer/, proofs/ and codegen/, never platoon_smo.attack or the CLI).
Modules: :mod:`.plant` (cars and Ploeg controller, exact ZOH), :mod:`.noise` (seeded bounded noise),
:mod:`.signals` (attack shapes), :mod:`.loop` (one sample; the numpy loop), :mod:`.driver` (the
compiled loop), :mod:`.scenarios` (healthy, quantifiable, stealthy, nonstealthy), :mod:`.checks`
(against the analytical conditions), :mod:`.run` (scenario -> files), :mod:`.figures` (Fig. 1-3),
:mod:`.commands` (``platoon-smo simulate``).
"""

__all__: list[str] = []
