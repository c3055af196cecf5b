"""Camera inputs of cached samples: images read from the dataset root, resized / padded, with
the matrices that project the GT into them (`CameraConfig`, docs/cameras.md).

Core and cache side only: no dataset devkit is imported here. Import the reader from
`mapdata.cameras.source`; this package itself stays light.
"""

from __future__ import annotations

from mapdata.cameras.config import CameraConfig

__all__ = ["CameraConfig"]
