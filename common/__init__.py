"""platoon_smo.common: what every layer uses (layer 0, it imports no other layer).

:mod:`.errors` (the exception classes), :mod:`.io` (atomic, deterministic writing of reports),
:mod:`.progress` (the terminal progress bar).
"""

__all__: list[str] = []
