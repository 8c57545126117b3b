"""Named blocks of NLP decision variables.

Transcriptions never index the NLP vector by hand: each block (states at the
nodes, controls, t_f, ...) is its own symbol with its own bounds and guess, and
``pack``/``unpack`` move between the named blocks and the flat vector.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

__all__ = ["VariableBlocks"]


@dataclass
class _Block:
    symbol: ca.MX
    lower: np.ndarray
    upper: np.ndarray


@dataclass
class VariableBlocks:
    """An ordered set of named matrix symbols with bounds."""

    blocks: dict[str, _Block] = field(default_factory=dict)

    def add(self, name: str, shape: tuple[int, int], lower=-np.inf, upper=np.inf) -> ca.MX:
        sym = ca.MX.sym(name, *shape)
        self.blocks[name] = _Block(sym, np.broadcast_to(np.asarray(lower, float), shape).copy(), np.broadcast_to(np.asarray(upper, float), shape).copy())
        return sym

    def shape(self, name: str) -> tuple[int, int]:
        return self.blocks[name].symbol.shape

    @property
    def vector(self) -> ca.MX:
        return ca.veccat(*[b.symbol for b in self.blocks.values()])

    def _flat(self, values: dict[str, np.ndarray]) -> np.ndarray:
        parts = []
        for name, b in self.blocks.items():
            v = np.broadcast_to(np.asarray(values[name], float), b.symbol.shape)
            parts.append(v.reshape(-1, order="F"))  # CasADi is column-major
        return np.concatenate(parts)

    def pack(self, values: dict[str, np.ndarray]) -> np.ndarray:
        """Flat NLP vector from a dict of blocks."""
        return self._flat(values)

    def unpack(self, w) -> dict[str, np.ndarray]:
        """Dict of blocks (2-D arrays) from a flat NLP vector."""
        w = np.asarray(w, float).ravel()
        out, k = {}, 0
        for name, b in self.blocks.items():
            n = b.symbol.numel()
            out[name] = w[k : k + n].reshape(b.symbol.shape, order="F")
            k += n
        return out

    @property
    def lower(self) -> np.ndarray:
        return self._flat({n: b.lower for n, b in self.blocks.items()})

    @property
    def upper(self) -> np.ndarray:
        return self._flat({n: b.upper for n, b in self.blocks.items()})
