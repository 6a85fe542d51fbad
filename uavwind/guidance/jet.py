"""Second-order jets: a value with its gradient and Hessian, carried by the chain rule.

The 3-D projected power (``projected_power_3d``) is written once, in arithmetic that works
on plain arrays and on ``Jet``s alike; evaluated on jets of the decision vector it returns
I with its closed-form T1 and T2.  The rules are the product and chain rules, written out:

    (p + q)'' = p'' + q'',   (p q)' = p q' + q p',   (p q)'' = p q'' + q p'' + p' q'^T + q' p'^T
    f(p)'  = f'(p) p',       f(p)'' = f'(p) p'' + f''(p) p' p'^T

No automatic differentiation is involved; ``uavwind check-hessian`` and the tests compare
the result with jax.grad / jax.hessian of the same expression evaluated on plain arrays.
Every operation is elementwise on the (n,) gradient and (n, n) Hessian (no dot products), so
its rounding is the same in a vmapped program as in a single one.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp


@dataclass(frozen=True)
class Jet:
    """A scalar with its gradient (n,) and Hessian (n, n) with respect to the decision vector.

    Not a tuple (a JAX array would try to read a tuple operand as an array): an array
    operand of ``+`` or ``*`` defers to the jet's reflected method.
    """

    value: jnp.ndarray
    gradient: jnp.ndarray
    hessian: jnp.ndarray

    @classmethod
    def variable(cls, value, index: int, n: int) -> "Jet":
        """The decision coordinate ``index`` of n, at ``value``: gradient e_index, Hessian 0."""
        value = jnp.asarray(value)
        return cls(value, jnp.zeros(n, value.dtype).at[index].set(1.0), jnp.zeros((n, n), value.dtype))

    def __add__(self, other):
        if isinstance(other, Jet):
            return Jet(self.value + other.value, self.gradient + other.gradient, self.hessian + other.hessian)
        return Jet(self.value + other, self.gradient, self.hessian)

    __radd__ = __add__

    def __neg__(self):
        return Jet(-self.value, -self.gradient, -self.hessian)

    def __sub__(self, other):
        return self + (-other)

    def __rsub__(self, other):
        return (-self) + other

    def __mul__(self, other):
        if isinstance(other, Jet):
            cross = jnp.outer(self.gradient, other.gradient)
            return Jet(
                self.value * other.value,
                self.value * other.gradient + other.value * self.gradient,
                self.value * other.hessian + other.value * self.hessian + (cross + cross.T),
            )
        return Jet(self.value * other, self.gradient * other, self.hessian * other)

    __rmul__ = __mul__

    def __truediv__(self, other):
        if isinstance(other, Jet):
            return self * reciprocal(other)
        return Jet(self.value / other, self.gradient / other, self.hessian / other)

    def __rtruediv__(self, other):
        return reciprocal(self) * other

    def __pow__(self, exponent: int):
        if exponent == 2:
            return self * self
        if exponent == 3:
            return self * self * self
        raise ValueError(f"Jet powers 2 and 3 only, not {exponent}")


def _chain(p: Jet, f, f1, f2) -> Jet:
    """f(p) for f with value ``f``, first derivative ``f1`` and second ``f2`` at p.value."""
    return Jet(f, f1 * p.gradient, f1 * p.hessian + f2 * jnp.outer(p.gradient, p.gradient))


def reciprocal(p):
    """1 / p."""
    if not isinstance(p, Jet):
        return 1.0 / p
    r = 1.0 / p.value
    return _chain(p, r, -(r * r), 2.0 * r * r * r)


def sincos(p):
    """(sin p, cos p)."""
    if not isinstance(p, Jet):
        return jnp.sin(p), jnp.cos(p)
    s, c = jnp.sin(p.value), jnp.cos(p.value)
    return _chain(p, s, c, -s), _chain(p, c, -s, -c)


def value(p):
    """The value of a jet (a plain array is its own value)."""
    return p.value if isinstance(p, Jet) else p
