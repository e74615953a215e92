"""Time every equations-of-motion term of the numpy backend, in one run.

Usage: ``make bench`` or ``python benchmarks/bench_eom.py [--variant thesis] [--number 2000]``.

Every call gets a different state from a pool, so the model's one-state cache
never hides the cost. Times are the best of several repeats (the machine is
shared); ratios against Pinocchio's ``computeAllTerms``, the rigid-body floor,
are measured in the same run and are the numbers to quote.
"""

from __future__ import annotations

import argparse
import itertools
import platform
import timeit

import numpy as np
import pinocchio as pin

import usm_dyn


def random_states(usm, n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        p = rng.normal(size=4)
        p /= np.linalg.norm(p)
        out.append(usm.layout.pack(rng.normal(size=3), p, rng.uniform(-1, 1, usm.n_joints), 0.5 * rng.normal(size=usm.nv)))
    return out


def bench(fn, states, number: int, repeat: int) -> float:
    """Best time per call [us] over ``repeat`` runs of ``number`` calls."""
    pool = itertools.cycle(states)
    return min(timeit.repeat(lambda: fn(next(pool)), number=number, repeat=repeat)) / number * 1e6


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--variant", default="thesis")
    parser.add_argument("--number", type=int, default=2000, help="calls per repeat")
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args(argv)

    usm = usm_dyn.load(args.variant)
    states = random_states(usm, 64)
    zeta_r = np.random.default_rng(1).normal(size=usm.nv)
    u_T, u_J = np.zeros(usm.n_thrusters), np.zeros(usm.n_joints)
    model, data = usm.pin_model, usm.pin_model.createData()
    pin_states = [usm.layout.to_pinocchio(x) for x in states]
    pin_pool = itertools.cycle(pin_states)

    def all_terms(_):
        q, v = next(pin_pool)
        pin.computeAllTerms(model, data, q, v)

    rows = [
        ("pin.computeAllTerms (rigid floor)", all_terms),
        ("mass_matrix M(q)", usm.mass_matrix),
        ("coriolis C(q,zeta) zeta", usm.coriolis),
        ("coriolis_matrix C(q,zeta)", usm.coriolis_matrix),
        ("damping D(q,zeta) zeta", usm.damping),
        ("damping D(q,zeta) zeta_r", lambda x: usm.damping(x, zeta_r)),
        ("drag_regressor phi", lambda x: usm.drag_regressor(x, zeta_r)),
        ("restoring g(q,R)", usm.restoring),
        ("thrust_matrix B(q)", usm.thrust_matrix),
        ("ee_jacobian J_b", usm.ee_jacobian),
        ("forward_dynamics zeta_dot", lambda x: usm.forward_dynamics(x, u_T, u_J)),
        ("state_derivative x_dot (validated)", lambda x: usm.state_derivative(x, u_T, u_J)),
        ("state_derivative (simulator path)", lambda x: usm.state_derivative_unchecked(x, u_T, u_J, None)),
    ]
    times = [(name, bench(fn, states, args.number, args.repeat)) for name, fn in rows]
    floor = times[0][1]
    print(f"usm-dyn {usm_dyn.__version__}, variant {usm.variant} (nv = {usm.nv}), numpy backend")
    print(f"Python {platform.python_version()}, pin {pin.__version__}, numpy {np.__version__}; best of {args.repeat} x {args.number} calls")
    print()
    print(f"| {'term':38s} | {'us/call':>9s} | {'x computeAllTerms':>17s} |")
    print(f"|{'-' * 40}|{'-' * 11}|{'-' * 19}|")
    for name, us in times:
        print(f"| {name:38s} | {us:9.1f} | {us / floor:17.1f} |")


if __name__ == "__main__":
    main()
