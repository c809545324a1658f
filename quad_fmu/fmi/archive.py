"""Archives written whole or not at all: an FMU or SSP is zipped under a temporary name
beside its target and renamed over it only when complete, so a failed or interrupted
build never leaves a half-written archive (nor replaces a good one)."""
from __future__ import annotations

import os
import zipfile
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_zip(target: str | os.PathLike):
    """``with atomic_zip(path) as zf:`` a deflated :class:`zipfile.ZipFile` that becomes
    ``path`` when the block ends without an exception; on an exception the partial
    archive is removed and ``path`` is left as it was."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    partial = target.with_name(f".{target.name}.{os.getpid()}.partial")
    try:
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zf:
            yield zf
        os.replace(partial, target)
    finally:
        partial.unlink(missing_ok=True)
