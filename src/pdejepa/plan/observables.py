"""The observables of every problem by name: what a probe reads out and an observable cost tracks.

Each problem registers its own (``Problem.observables``: the cavity's kinetic energy,
enstrophy, ...; the transport PDE's norm, ...); names are unique across problems, so a cost
string names one without naming its problem, and a controller checks it is its problem's.
"""

from __future__ import annotations

from pdejepa.problem import PROBLEMS, Observable

OBSERVABLES: dict[str, Observable] = {}
for _problem in PROBLEMS.values():
    for _name, _fn in _problem.observables.items():
        if _name in OBSERVABLES:
            raise RuntimeError(f"observable {_name!r} is registered by two problems")
        OBSERVABLES[_name] = _fn

