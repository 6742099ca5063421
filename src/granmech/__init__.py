"""granmech: micromechanics of granular solids (Chang & Misra's uniform strain theory
and quasi-static simulation).

The Python API (:mod:`granmech.api`): :func:`read_packing`, :func:`generate_packing`,
:func:`moduli`, :func:`run`, :func:`open_run`, :func:`reproduce`, :func:`sweep`; and
the data types :class:`Packing`, :class:`ContactSet` with :func:`detect_contacts`.
The top-level names are imported lazily, so that the command line can set up the
numerical libraries before numpy loads.

What lives here: the layers of ``tests/test_architecture.py``, bottom up --
:mod:`granmech.errors`; :mod:`granmech.runtime`; the core (:mod:`granmech.packing`,
:mod:`granmech.contacts`, ...); :mod:`granmech.laws`; :mod:`granmech.io`;
:mod:`granmech.mechanics`; :mod:`granmech.engines`; :mod:`granmech.hypotheses`;
:mod:`granmech.generation`; :mod:`granmech.runs`; :mod:`granmech.study`;
:mod:`granmech.ensembles`; :mod:`granmech.api` and :mod:`granmech.cli`.

May import: every layer (it is the top).
"""

from .runtime.threads import prefer_openmp as _prefer_openmp
from .version import __version__

_prefer_openmp()  # numba's threading layer (granmech.runtime.threads.THREADING_LAYERS)

_API = ("read_packing", "generate_packing", "moduli", "run", "open_run", "Run", "reproduce", "sweep")
__all__ = ["Packing", "ContactSet", "detect_contacts", *_API, "__version__"]


def __getattr__(name):
    if name == "Packing":
        from .packing import Packing

        return Packing
    if name in ("ContactSet", "detect_contacts"):
        from . import contacts

        return getattr(contacts, name)
    if name in _API:
        from . import api

        return getattr(api, name)
    raise AttributeError(f"module 'granmech' has no attribute {name!r}")
