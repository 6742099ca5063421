"""granmech's version (the one declaration below the package's API: the low layers
record it without importing the package)."""

__version__ = "0.1.0"
