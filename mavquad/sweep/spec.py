"""A sweep as data: varied keys (a Cartesian grid) and sampled keys (Monte Carlo with a seed).

``--vary KEY=V1,V2,...`` or ``--vary KEY=LO:HI:N`` (N values from LO to HI inclusive) give a
:class:`Vary`; ``--sample KEY=LO:HI`` (uniform) or ``KEY=normal:MEAN:SD`` give a :class:`Sample`.
A :class:`SweepSpec` crosses the grid of every ``Vary`` (the first key varies slowest) with
``n_samples`` draws of the sampled keys: the draws come from ``numpy.random.default_rng(seed)``,
key by key in the order given, and the same draws are flown at every grid point (common random
numbers: grid points differ only by the varied keys). Row i of :meth:`SweepSpec.rows` is flight i.
"""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass

import numpy as np

from mavquad.params import ParamsError
from mavquad.sweep.keys import Value, key, parse_value

__all__ = ["Sample", "SweepSpec", "Vary", "parse_sample", "parse_vary"]

DISTRIBUTIONS = ("uniform", "normal")


@dataclass(frozen=True, slots=True)
class Vary:
    """One grid axis: a key and its values."""

    key: str
    values: tuple[Value, ...]


@dataclass(frozen=True, slots=True)
class Sample:
    """One sampled key: uniform on [a, b) or normal with mean a and standard deviation b."""

    key: str
    distribution: str
    a: float
    b: float

    def draw(self, rng: np.random.Generator, n: int) -> np.ndarray:
        if self.distribution == "uniform":
            return rng.uniform(self.a, self.b, n)
        return rng.normal(self.a, self.b, n)


def _split(arg: str, flag: str) -> tuple[str, str]:
    name, sep, rest = arg.partition("=")
    if not sep or not name.strip() or not rest.strip():
        raise ParamsError(f"{flag} {arg!r}: expected KEY=VALUES")
    return name.strip(), rest.strip()


def _number(text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ParamsError(f"{what}: expected a number, got {text!r}") from None
    if not np.isfinite(v):
        raise ParamsError(f"{what}: must be finite, got {text!r}")
    return v


def parse_vary(arg: str) -> Vary:
    """``KEY=V1,V2,...`` or ``KEY=LO:HI:N``."""
    name, rest = _split(arg, "--vary")
    k = key(name)
    parts = rest.split(":")
    if len(parts) == 3 and k.numeric:
        lo, hi = _number(parts[0], name), _number(parts[1], name)
        try:
            n = int(parts[2])
        except ValueError:
            raise ParamsError(f"{name}: LO:HI:N needs an integer N, got {parts[2]!r}") from None
        if n < 1 or (n == 1 and lo != hi):
            raise ParamsError(f"{name}: LO:HI:N needs N >= 2 (or LO = HI), got {n}")
        grid = np.array([float(f"{v:.12g}") for v in np.linspace(lo, hi, n)])  # 0.65, not 0.6499999999999999
        if k.kind is int:
            if not np.all(grid == np.round(grid)):
                raise ParamsError(f"{name}: an integer key; LO:HI:N gives non-integer values")
            return Vary(name, tuple(int(v) for v in grid))
        return Vary(name, tuple(float(v) for v in grid))
    values = tuple(parse_value(k, v) for v in rest.split(","))
    if len(set(values)) != len(values):
        raise ParamsError(f"{name}: a value is repeated")
    return Vary(name, values)


def parse_sample(arg: str) -> Sample:
    """``KEY=LO:HI`` (uniform) or ``KEY=uniform:LO:HI`` or ``KEY=normal:MEAN:SD``."""
    name, rest = _split(arg, "--sample")
    k = key(name)
    if not k.numeric or k.kind is int:
        raise ParamsError(f"{name}: only real-valued keys can be sampled")
    parts = rest.split(":")
    if len(parts) == 2:
        parts = ["uniform", *parts]
    if len(parts) != 3 or parts[0] not in DISTRIBUTIONS:
        raise ParamsError(f"{name}: expected LO:HI, uniform:LO:HI or normal:MEAN:SD, got {rest!r}")
    a, b = _number(parts[1], name), _number(parts[2], name)
    if parts[0] == "uniform" and not a < b:
        raise ParamsError(f"{name}: uniform LO:HI needs LO < HI, got {rest!r}")
    if parts[0] == "normal" and not b > 0:
        raise ParamsError(f"{name}: normal:MEAN:SD needs SD > 0, got {rest!r}")
    return Sample(name, parts[0], a, b)


@dataclass(frozen=True, slots=True)
class SweepSpec:
    """The grid of ``varies`` crossed with ``n_samples`` draws of ``samples`` (seeded)."""

    varies: tuple[Vary, ...] = ()
    samples: tuple[Sample, ...] = ()
    n_samples: int = 0
    seed: int = 0

    def __post_init__(self) -> None:
        names = [v.key for v in self.varies] + [s.key for s in self.samples]
        dup = next((n for n in names if names.count(n) > 1), None)
        if dup is not None:
            raise ParamsError(f"{dup}: given more than once")
        if self.samples and self.n_samples < 1:
            raise ParamsError(f"--samples: must be at least 1, got {self.n_samples}")
        if not self.samples and self.n_samples:
            raise ParamsError("--samples: needs at least one --sample KEY=...")

    @property
    def monte_carlo(self) -> bool:
        return bool(self.samples)

    @property
    def keys(self) -> list[str]:
        """The columns a row sets, grid keys first."""
        return [v.key for v in self.varies] + [s.key for s in self.samples]

    def __len__(self) -> int:
        return int(np.prod([len(v.values) for v in self.varies])) * (self.n_samples if self.samples else 1)

    def draws(self) -> dict[str, np.ndarray]:
        """The sampled keys' values, ``n_samples`` each, reproducible from the seed."""
        rng = np.random.default_rng(self.seed)
        return {s.key: s.draw(rng, self.n_samples) for s in self.samples}

    def rows(self) -> list[tuple[dict[str, Value], int]]:
        """Flight i's values and its sample index (-1 without sampling), in flight order."""
        draws = self.draws()
        n = self.n_samples if self.samples else 0
        out: list[tuple[dict[str, Value], int]] = []
        for point in itertools.product(*(v.values for v in self.varies)):
            grid = dict(zip((v.key for v in self.varies), point, strict=True))
            if not n:
                out.append((grid, -1))
            out += [({**grid, **{k: float(d[j]) for k, d in draws.items()}}, j) for j in range(n)]
        return out

    def to_json(self) -> str:
        """A stable text of the spec (``--resume`` compares it)."""
        return json.dumps({"vary": [[v.key, list(v.values)] for v in self.varies],
                           "sample": [[s.key, s.distribution, s.a, s.b] for s in self.samples],
                           "samples": self.n_samples, "seed": self.seed})
