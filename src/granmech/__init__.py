from .packing import Packing
from .contacts import ContactSet, detect_contacts
__version__ = "0.1.0"
__all__ = ["Packing", "ContactSet", "detect_contacts", "__version__"]
