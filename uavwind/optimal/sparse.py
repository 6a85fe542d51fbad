"""A nonlinear program made of small dense blocks, with its sparse derivatives from JAX.

A direct transcription couples few variables per constraint: a collocation defect reads the
two nodes of its interval (and its midpoint) and the free parameters, a path constraint one
node.  Each constraint group here is one function of a short *local* vector (and of the
problem's parameters p), evaluated for every block under ``vmap``; ``index[b]`` says where
block ``b``'s local vector sits in the decision vector z.  The sparsity therefore comes from the construction, not from probing:

* Jacobian: block b's rows hold entries at columns ``index[b]`` only, one dense
  ``jacfwd`` block each (structural zeros inside a block are kept: a few per cent more
  entries, and no pattern that a particular point could get wrong).
* Lagrangian Hessian: sum over blocks of the Hessian of ``lambda_b . c(u_b)`` in the local
  vector (``jax.hessian`` under ``vmap``), scattered into the upper triangle of z x z;
  entries that several blocks share (a node between two intervals, the free parameters)
  are summed.

Cost: one ``vmap``-ed dense Jacobian or Hessian of the local function per call, i.e. work
linear in the number of blocks (nodes), where a dense Jacobian of z would be quadratic.

The parameters p (a pytree: the aircraft, the wind's realization) are an input of the
compiled functions, not constants in them: one NLP, compiled once, serves every wind,
aircraft and bound of the same structure (a sweep's grid of windows).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np


class Block(NamedTuple):
    """One group of constraints (or the objective): ``function(z[index[b]], data[b], p) -> (m,)``
    for each block b.

    Attributes:
        function: a pure function of a local vector (n_local,), the block's constant data
            (e.g. an interval's number) and the NLP's parameters p, returning (m,) values.
        index: (blocks, n_local) integer positions of each block's local vector in z.
        data: (blocks, d) constants of each block (``None``: none).
    """

    function: Callable
    index: np.ndarray
    data: np.ndarray | None = None

    def constants(self) -> np.ndarray:
        return np.zeros((self.index.shape[0], 0)) if self.data is None else np.asarray(self.data, float)


class Pattern(NamedTuple):
    """A sparse matrix's structure in compressed-column order.

    Attributes:
        shape: (rows, columns).
        rows, cols: (nnz,) the structural nonzeros, sorted by column, then row.
        scatter: (entries,) for each computed block entry, its nonzero (``-1``: dropped,
            the lower triangle of a Hessian); duplicates are summed.
    """

    shape: tuple
    rows: np.ndarray
    cols: np.ndarray
    scatter: np.ndarray


def _pattern(shape, rows, cols, keep=None) -> Pattern:
    rows, cols = np.asarray(rows).ravel(), np.asarray(cols).ravel()
    keep = np.ones(rows.shape, bool) if keep is None else np.asarray(keep).ravel()
    key = cols.astype(np.int64) * shape[0] + rows  # column-major: casadi's (and CCS) order
    unique, inverse = np.unique(key[keep], return_inverse=True)
    scatter = np.full(rows.shape, -1, dtype=np.int64)
    scatter[keep] = inverse
    return Pattern(shape, (unique % shape[0]).astype(np.int64), (unique // shape[0]).astype(np.int64), scatter)


def _sizes(blocks, z0, parameters):
    return [int(jax.eval_shape(b.function, jnp.zeros(b.index.shape[1], z0.dtype), b.constants()[0], parameters).shape[0])
            for b in blocks]


class SparseNLP:
    """min f(z) subject to bounds on g(z), from ``objective`` (blocks of one value each,
    summed: one ``Block`` or a list of them) and the constraint ``groups`` (module docstring);
    ``parameters``: an example of the pytree p every function takes (its structure, shapes
    and dtypes are fixed; its values are an input).

    Attributes:
        n: number of decision variables.
        m: number of constraints (the groups' rows in order, block by block).
        jacobian_pattern, hessian_pattern: ``Pattern`` of the constraint Jacobian and of the
            upper triangle of the Lagrangian Hessian.
        objective, constraints, gradient, jacobian, hessian: jitted functions of (z, p) (the
            Hessian's of (z, sigma, lambda, p): the objective factor and the multipliers)
            returning values, the gradient (dense), and the nonzeros of the two patterns.
    """

    def __init__(self, n: int, objective: Block, groups: list[Block], parameters=(), dtype=jnp.float64):
        self.n = n
        z0 = jnp.zeros(n, dtype)
        self.groups = list(groups)
        self.sizes = _sizes(self.groups, z0, parameters)
        self.m = int(sum(s * g.index.shape[0] for s, g in zip(self.sizes, self.groups)))
        self._objective = [objective] if isinstance(objective, Block) else list(objective)
        # Jacobian: block b of group g has rows offset_g + b m_g + i, columns index[b, j].
        rows, cols, offset = [], [], 0
        for size, g in zip(self.sizes, self.groups):
            nb, nl = g.index.shape
            r = offset + np.arange(nb)[:, None, None] * size + np.arange(size)[None, :, None]
            rows.append(np.broadcast_to(r, (nb, size, nl)).ravel())
            cols.append(np.broadcast_to(g.index[:, None, :], (nb, size, nl)).ravel())
            offset += nb * size
        self.jacobian_pattern = _pattern((self.m, n), np.concatenate(rows), np.concatenate(cols))
        # Hessian: the objective's block, then each group's, upper triangle of z x z.
        rows, cols = [], []
        for g in [*self._objective, *self.groups]:
            nb, nl = g.index.shape
            rows.append(np.broadcast_to(g.index[:, :, None], (nb, nl, nl)).ravel())
            cols.append(np.broadcast_to(g.index[:, None, :], (nb, nl, nl)).ravel())
        rows, cols = np.concatenate(rows), np.concatenate(cols)
        self.hessian_pattern = _pattern((n, n), rows, cols, keep=rows <= cols)
        self.objective = jax.jit(self._objective_value)
        self.gradient = jax.jit(jax.grad(self._objective_value))
        self.constraints = jax.jit(self._constraint_values)
        self.jacobian = jax.jit(self._jacobian_values)
        self.hessian = jax.jit(self._hessian_values)

    def _objective_value(self, z, p):
        return sum(jnp.sum(jax.vmap(o.function, (0, 0, None))(z[o.index], o.constants(), p)[:, 0])
                   for o in self._objective)

    def _constraint_values(self, z, p):
        return jnp.concatenate([jax.vmap(g.function, (0, 0, None))(z[g.index], g.constants(), p).ravel()
                                for g in self.groups])

    def _jacobian_values(self, z, p):
        entries = jnp.concatenate([jax.vmap(jax.jacfwd(g.function), (0, 0, None))(z[g.index], g.constants(), p).ravel()
                                   for g in self.groups])
        return _scatter(entries, self.jacobian_pattern)

    def _hessian_values(self, z, sigma, lam, p):
        parts, offset = [], 0
        for o in self._objective:
            term = jax.hessian(lambda u, d, q, f=o.function: f(u, d, q)[0])
            parts.append(sigma * jax.vmap(term, (0, 0, None))(z[o.index], o.constants(), p).ravel())
        for size, g in zip(self.sizes, self.groups):
            nb = g.index.shape[0]
            weights = lam[offset:offset + nb * size].reshape(nb, size)
            offset += nb * size
            weighted = jax.hessian(lambda u, d, w, q, f=g.function: jnp.dot(w, f(u, d, q)))
            parts.append(jax.vmap(weighted, (0, 0, 0, None))(z[g.index], g.constants(), weights, p).ravel())
        return _scatter(jnp.concatenate(parts), self.hessian_pattern)

    def dense_jacobian(self, z, p) -> np.ndarray:
        """The constraint Jacobian as a dense array, for checks."""
        return _dense(self.jacobian(z, p), self.jacobian_pattern)

    def dense_hessian(self, z, sigma, lam, p) -> np.ndarray:
        """The full (symmetric) Lagrangian Hessian as a dense array, for checks."""
        upper = _dense(self.hessian(z, sigma, lam, p), self.hessian_pattern)
        return upper + np.triu(upper, 1).T


def _scatter(entries, pattern: Pattern):
    nnz = pattern.rows.shape[0]
    keep = pattern.scatter >= 0
    return jnp.zeros(nnz, entries.dtype).at[pattern.scatter[keep]].add(entries[keep])


def _dense(values, pattern: Pattern) -> np.ndarray:
    out = np.zeros(pattern.shape)
    out[pattern.rows, pattern.cols] = np.asarray(values)
    return out
