"""granmech: micromechanics of granular solids (Chang & Misra's uniform strain theory
and quasi-static simulation).  The top-level names are imported lazily, so that the
command line can set up the numerical libraries before numpy loads."""

__version__ = "0.1.0"
__all__ = ["Packing", "ContactSet", "detect_contacts", "__version__"]


def __getattr__(name):
    if name == "Packing":
        from .packing import Packing

        return Packing
    if name in ("ContactSet", "detect_contacts"):
        from . import contacts

        return getattr(contacts, name)
    raise AttributeError(f"module 'granmech' has no attribute {name!r}")
