"""Shared checks for the spherical and spatial chain tests: derivatives by central differences,
known linkages and their motions, and tasks made from them."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from solver.algebra import rotation_translation_from_dual_quaternion
from solver.chains.protocol import Chain, ClosedChain
from solver.synthesis.multistart import Problem, Task, prepare, run_start
from solver.synthesis.schema import parse_synthesis

Array = NDArray[np.float64]


def central_difference(f: Callable[[Array], Array], x: Array, h: float) -> Array:
    """``df/dx`` (n, *f.shape) by central differences of step ``h``."""
    out = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = h
        out.append((f(x + e) - f(x - e)) / (2 * h))
    return np.array(out)


def assert_close(analytic: Array, numeric: Array, rtol: float, what: str) -> None:
    """``|analytic - numeric| <= rtol * (1 + max |numeric|)``, elementwise."""
    err = float(np.abs(analytic - numeric).max())
    scale = 1.0 + float(np.abs(numeric).max())
    assert err <= rtol * scale, f"{what}: max error {err:.3g} vs scale {scale:.3g}"


def check_derivatives(chain: Chain, params: Array, joints: Array, branch: int = 1,
                      h: float = 1e-6, rtol: float = 1e-6) -> None:
    """Assert that ``param_jacobian`` and ``evaluate(order=1, 2)`` match central differences.

    Parameters
    ----------
    joints : ndarray, shape (N, n_joints)
        Valid joints of the design.
    """
    man = chain.manifold(params, branch)
    _, valid, D_j, D_jj = man.evaluate(joints, 2)
    assert valid.all()
    # dD/dparams at fixed joints (a closed chain's phi follows the closure)
    J = man.param_jacobian(joints)  # (N, P, k)
    num = central_difference(lambda p: chain.manifold(p, branch).evaluate(joints)[0], params, h)
    assert_close(J, num.transpose(1, 0, 2), rtol, f"{chain.name} param_jacobian")
    # joint derivatives, one row (location) at a time
    for n in range(len(joints)):
        def at(x: Array, order: int) -> tuple[Array, ...]:
            return man.evaluate(x[None], order)

        num1 = central_difference(lambda x: at(x, 0)[0][0], joints[n], h)
        assert_close(D_j[n], num1, rtol, f"{chain.name} dD/djoints")
        num2 = central_difference(lambda x: at(x, 1)[2][0], joints[n], h)
        assert_close(D_jj[n], num2, rtol, f"{chain.name} d2D/djoints2")
        # the first-order call agrees with the second-order one
        assert_close(at(joints[n], 1)[2][0], D_j[n], 1e-12, f"{chain.name} order 1 vs 2")


def closing_link(chain: ClosedChain, frames2: Array, D0: Array) -> Array:
    """The follower's link parameters that put the motion point ``D0`` (k,) on dyad 2.

    ``frames2`` (2 n_frame,) holds the follower's fixed and moving frame parameters; the
    link constraint ``e^T P_i e = c_i(link)`` with ``e = g2* D0 h2*`` is inverted:
    ``sin^2(alpha/2) = e^T P_0 e`` and, for a C joint, ``(a/2) sin(alpha) = e^T P_1 e``.
    """
    fam, alg = chain.family, chain.family.algebra
    nf = fam.n_frame
    g2 = fam.frame_fixed(frames2[:nf])[0]
    h2 = fam.frame_moving(frames2[nf:])[0]
    e = alg.mul(alg.mul(alg.conj(g2), D0), alg.conj(h2))
    c = np.einsum("i,eij,j->e", e, fam.link_P, e)
    alpha = 2 * np.arcsin(np.sqrt(np.clip(c[0], 0.0, 1.0)))
    if fam.n_link == 1:
        return np.array([alpha])
    return np.array([alpha, 2 * c[1] / np.sin(alpha)])


def full_turn_linkage(chain: ClosedChain, rng: np.random.Generator,
                      sample_dyad: Callable[[np.random.Generator], Array],
                      joints0: Callable[[np.random.Generator], Array], tries: int = 200) -> tuple[Array, int]:
    """A random closed chain whose crank turns fully round on its branch, and that branch.

    Dyad 1 is drawn, its motion point at ``joints0`` (open-chain joints) fixes dyad 2's link
    (:func:`closing_link`), and draws are rejected until the crank circle is assemblable
    everywhere with no point near a dead point.
    """
    nd, nl = chain.n_dyad, chain.family.n_link
    crank = np.linspace(0.0, 2 * np.pi, 180, endpoint=False)
    grid = np.zeros((crank.size, chain.n_joints))
    grid[:, 0] = crank
    for _ in range(tries):
        p1, p2 = sample_dyad(rng), sample_dyad(rng)
        D0 = chain.dyad.manifold(p1).evaluate(joints0(rng)[None])[0][0]
        params = np.concatenate([p1, p2[: nd - nl], closing_link(chain, p2[: nd - nl], D0)])
        for branch in (1, -1):
            man = chain.manifold(params, branch)
            _, valid, D_j = man.evaluate(grid, 1)
            if valid.all() and np.abs(D_j).max() < 20:
                return params, branch
    raise AssertionError("no full-turn linkage drawn")


def motion(chain: Chain, params: Array, branch: int, joints: Array) -> Array:
    """Image points ``D`` (N, k) of a design at joints (N, n_joints), all assemblable."""
    D, valid = chain.manifold(params, branch).evaluate(joints)[:2]
    assert valid.all()
    return D


def locations_from_points(D: Array) -> list[dict[str, Any]]:
    """Request locations of unit quaternions (N, 4) or dual quaternions (N, 8)."""
    if D.shape[1] == 4:
        return [{"quaternion": d.tolist()} for d in D]
    rot, t = rotation_translation_from_dual_quaternion(D)
    return [{"quaternion": r.tolist(), "translation": tt.tolist()} for r, tt in zip(rot, t)]


def task_for(chain: Chain, locations: list[dict[str, Any]], starts: int, seed: int = 0,
             **options: Any) -> Task:
    body = {"chain": chain.name, "locations": locations, "starts": starts, "seed": seed}
    if options:
        body["options"] = options
    return prepare(parse_synthesis(body))


def run_starts(task: Task) -> list[dict[str, Any]]:
    """Every start of a task, in order."""
    return [run_start(task, i) for i in range(task.total_starts)]


def objective(task: Task, params: Array, branch: int = 1) -> float:
    """The task's objective ``f`` at a design (scaled parameters)."""
    return Problem(task, branch).fun(np.asarray(params, dtype=float))
