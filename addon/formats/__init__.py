"""Scan file readers: bytes -> :class:`addon.core.scanset.ScanSet`. No bpy here.

``read(path, **options)`` picks the reader from the file extension (filled by the import issue).
"""

from .errors import ScanFormatError

__all__ = ["ScanFormatError"]
