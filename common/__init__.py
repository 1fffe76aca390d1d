"""platoon_smo.common: what every layer uses (layer 0, it imports no other layer).

:mod:`.errors` (the exception classes), :mod:`.io` (atomic, deterministic writing of reports),
:mod:`.progress` (the terminal progress bar), :mod:`.numbers` (rounding), :mod:`.validate` and
:mod:`.limits` (bad input refused before computing), :mod:`.outputs`, :mod:`.manifest` and
:mod:`.temps` (runs that write all their outputs or none, and say what they wrote),
:mod:`.buildcache` (compiled libraries loaded only when verified).
"""

__all__: list[str] = []
