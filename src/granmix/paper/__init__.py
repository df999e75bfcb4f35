"""Reproductions of published results, one sub-package per paper (PySDM's layout).

:data:`PAPERS` maps each paper's name to its package; :func:`reproduce` runs the default
one, McCoy & Madras (2005), the paper granmix implements.
"""

from __future__ import annotations

from . import McCoy_Madras_2005
from .McCoy_Madras_2005 import reproduce

#: The papers reproduced, by source name.
PAPERS = {"McCoy_Madras_2005": McCoy_Madras_2005}

__all__ = ["PAPERS", "reproduce", "McCoy_Madras_2005"]
