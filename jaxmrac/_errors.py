"""Exceptions raised by jaxmrac."""


class NoSolutionError(ValueError):
    """No positive-definite solution of the parameter-dependent Riccati equation (2.24) exists.

    Raised by `jaxmrac.design.solve_pdre` with the reason (Hamiltonian eigenvalues on the
    imaginary axis, $X_1$ singular, or $P$ not positive definite), and by design routines that
    depend on it.
    """
