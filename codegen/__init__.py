"""casadi symbolic model and generated C for the fast inner loop (issue 4)."""
