"""Where identified coefficients came from: a provenance entry per data source."""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..model.files import file_sha256

__all__ = ["source_entry"]


def source_entry(data) -> dict:
    """A JSON-ready description of one data source, with a SHA-256 that identifies it.

    Parameters
    ----------
    data : pandas.DataFrame, mapping or str
        What a fit read.

    Returns
    -------
    dict
        ``{"path": str, "sha256": hex}`` for a file (the hash of its bytes);
        ``{"kind": "DataFrame" | "mapping", "sha256": hex}`` otherwise (the hash
        of each column's name and float64 values, in column order).

    Examples
    --------
    >>> from pmctl.identify.provenance import source_entry
    >>> source_entry({"P": [1e5, 2e5]})["kind"]
    'mapping'
    """
    if isinstance(data, (str, Path)):
        return {"path": str(data), "sha256": file_sha256(data)}
    digest = hashlib.sha256()
    if hasattr(data, "columns"):
        kind, items = "DataFrame", [(str(c), data[c].to_numpy()) for c in data.columns]
    elif isinstance(data, Mapping):
        kind, items = "mapping", [(str(k), v) for k, v in data.items()]
    else:
        return {"kind": type(data).__name__}
    for name, values in items:
        digest.update(name.encode())
        try:
            digest.update(np.ascontiguousarray(values, dtype=float).tobytes())
        except (TypeError, ValueError):
            digest.update(repr(list(values)).encode())
    return {"kind": kind, "sha256": digest.hexdigest()}
