"""
The equations of motion and their terms
=======================================

The thesis robot (spec §2): nine links, eight joints, ten thrusters. At the thesis's initial
configuration with the end-effector at the origin, every term of

    M(q) zeta_dot + C(q, zeta) zeta + D(q, zeta) zeta + g(q, R) = B(q) u_T + [0; u_J]

is one call (thesis (2.27)), here at a bent and moving state. The mass matrix includes the
added mass; its eigenvalues span three decades, from the light joint modules to the heavy
base, which is why one constant derivative gain cannot serve every mode at one sample rate (spec §11).
"""

import matplotlib.pyplot as plt
import numpy as np

import usm_dyn
from usm_dyn import state_with_ee_at, thesis_initial_joints

usm = usm_dyn.load("thesis")
x = state_with_ee_at(usm, thesis_initial_joints(usm))
rng = np.random.default_rng(0)
x[usm.layout.q] += 0.3  # bent: straight, weight and buoyancy cancel and g is zero
x[usm.layout.zeta] = 0.2 * rng.normal(size=usm.nv)  # moving, so that C and D are not zero

M = usm.mass_matrix(x)
terms = {
    "C(q, zeta) zeta": usm.coriolis(x),
    "D(q, zeta) zeta": usm.damping(x),
    "g(q, R)": usm.restoring(x),
}
B = usm.thrust_matrix(x)
print(f"state: {x.size} entries; M {M.shape}, B {B.shape}")
for name, value in terms.items():
    print(f"{name:>16}: |.| = {np.linalg.norm(value):8.3f} (N, N m)")

# %%
# ``M_dot - 2 C`` is skew-symmetric (thesis property 2.2, (2.43)): checked along a short step.
C = usm.coriolis_matrix(x)
h = 1e-6
z = x[usm.layout.zeta]
x_next = usm_dyn.simulate(usm, x, h, dt_out=h).x[-1]
M_dot = (usm.mass_matrix(x_next) - M) / h
S = M_dot - 2 * C
print(f"largest |S + S^T| / |S|: {np.abs(S + S.T).max() / np.abs(S).max():.1e} (a finite difference)")

# %%
# The mass matrix and its spectrum.
eig = np.linalg.eigvalsh(M)
fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.6))
im = a.imshow(np.log10(np.abs(M) + 1e-6), cmap="viridis")
a.set_title("log10 |M| (rows, columns: zeta)")
fig.colorbar(im, ax=a)
b.semilogy(eig, "o")
b.set_xlabel("index")
b.set_ylabel("eigenvalue of M [kg, kg m^2]")
b.set_title(f"spread {eig.max() / eig.min():.0f}x")
fig.tight_layout()
