"""Camera-path JSON files: writing (atomically). The format and its reader live in
:mod:`addon.core.camera_path` (:func:`~addon.core.camera_path.read_path`,
:func:`~addon.core.camera_path.path_to_json`)."""

from __future__ import annotations

from ..core.camera_path import CameraPath, path_to_json
from .atomic import write_text


def write_path(cp: CameraPath, path) -> None:
    """Write a path as JSON, one keyframe per line, atomically (temporary file, then rename)."""
    write_text(path, path_to_json(cp))
