"""The version of emdyn: in the cache key of every compiled library, in generated/'s record."""

__version__ = "0.1.0"
