"""Independent truth for the tests, in plain NumPy: no code from sff_jax.

- `kepler_propagate`: closed-form two-body propagation with Lagrange f and g coefficients
  (Battin, "An Introduction to the Mathematics and Methods of Astrodynamics", §4.3), Kepler's
  equation in the eccentric-anomaly difference solved by Newton's method.
- `hill_to_eci` / `eci_to_hill`: the Hill-frame maps for a Keplerian chief (frame rate h/r²).
- `elements_to_rv`: classical elements → ECI (Vallado, "Fundamentals of Astrodynamics", alg. 10).
- `hcw_closed_form`: the HCW state-transition matrix (Vallado §6.8), thesis state order.
- `central_jacobian`: the Jacobian of any vector function by central differences.
"""

import numpy as np


def elements_to_rv(a, e, i, raan, argp, nu, mu):
    p = a * (1 - e**2)
    r_pf = p / (1 + e * np.cos(nu)) * np.array([np.cos(nu), np.sin(nu), 0.0])
    v_pf = np.sqrt(mu / p) * np.array([-np.sin(nu), e + np.cos(nu), 0.0])
    cO, sO, ci, si, cw, sw = (np.cos(raan), np.sin(raan), np.cos(i), np.sin(i), np.cos(argp),
                              np.sin(argp))
    rot = np.array([
        [cO * cw - sO * sw * ci, -cO * sw - sO * cw * ci, sO * si],
        [sO * cw + cO * sw * ci, -sO * sw + cO * cw * ci, -cO * si],
        [sw * si, cw * si, ci],
    ])  # perifocal → ECI
    return rot @ r_pf, rot @ v_pf


def kepler_propagate(r0, v0, t, mu):
    """ECI state after time t (s) on the two-body orbit through (r0, v0); elliptic orbits."""
    r0n = np.linalg.norm(r0)
    a = 1.0 / (2.0 / r0n - v0 @ v0 / mu)
    n = np.sqrt(mu / a**3)
    sigma0 = (r0 @ v0) / np.sqrt(mu)
    dE = n * t
    for _ in range(50):
        F = dE + sigma0 / np.sqrt(a) * (1 - np.cos(dE)) - (1 - r0n / a) * np.sin(dE) - n * t
        dF = 1 + sigma0 / np.sqrt(a) * np.sin(dE) - (1 - r0n / a) * np.cos(dE)
        step = F / dF
        dE -= step
        if abs(step) < 1e-15:
            break
    r = a + (r0n - a) * np.cos(dE) + sigma0 * np.sqrt(a) * np.sin(dE)
    f = 1 - a / r0n * (1 - np.cos(dE))
    g = t + np.sqrt(a**3 / mu) * (np.sin(dE) - dE)
    fdot = -np.sqrt(mu * a) / (r * r0n) * np.sin(dE)
    gdot = 1 - a / r * (1 - np.cos(dE))
    return f * r0 + g * v0, fdot * r0 + gdot * v0


def _hill_basis(r, v):
    x = r / np.linalg.norm(r)
    h = np.cross(r, v)
    z = h / np.linalg.norm(h)
    return np.stack([x, np.cross(z, x), z]), np.linalg.norm(h) / (r @ r)


def hill_to_eci(X, r_c, v_c):
    """Deputy ECI state from its Hill state X (thesis order) about a two-body chief (r_c, v_c)."""
    C, w = _hill_basis(r_c, v_c)
    rho, rho_dot = np.array([X[0], X[2], X[4]]), np.array([X[1], X[3], X[5]])
    omega = np.array([0.0, 0.0, w])
    return r_c + C.T @ rho, v_c + C.T @ (rho_dot + np.cross(omega, rho))


def eci_to_hill(r_d, v_d, r_c, v_c):
    C, w = _hill_basis(r_c, v_c)
    rho = C @ (r_d - r_c)
    rho_dot = C @ (v_d - v_c) - np.cross([0.0, 0.0, w], rho)
    return np.array([rho[0], rho_dot[0], rho[1], rho_dot[1], rho[2], rho_dot[2]])


def two_body_hill_trajectory(X0, chief_elements, ts, mu):
    """Hill states (len(ts), 6) of a free deputy about a two-body chief, in closed form."""
    a, e, i, raan, argp, nu0 = chief_elements
    r_c0, v_c0 = elements_to_rv(a, e, i, raan, argp, nu0, mu)
    r_d0, v_d0 = hill_to_eci(X0, r_c0, v_c0)
    out = []
    for t in ts:
        r_c, v_c = kepler_propagate(r_c0, v_c0, t, mu)
        r_d, v_d = kepler_propagate(r_d0, v_d0, t, mu)
        out.append(eci_to_hill(r_d, v_d, r_c, v_c))
    return np.array(out)


def hcw_closed_form(X0, w, t):
    """HCW solution X(t) from X0 (thesis order) for mean motion w (Vallado eq. 6-66)."""
    x0, vx0, y0, vy0, z0, vz0 = X0
    s, c = np.sin(w * t), np.cos(w * t)
    x = vx0 / w * s - (3 * x0 + 2 * vy0 / w) * c + (4 * x0 + 2 * vy0 / w)
    vx = vx0 * c + (3 * w * x0 + 2 * vy0) * s
    y = (6 * x0 + 4 * vy0 / w) * s + 2 * vx0 / w * c - (6 * w * x0 + 3 * vy0) * t \
        + (y0 - 2 * vx0 / w)
    vy = (6 * w * x0 + 4 * vy0) * c - 2 * vx0 * s - (6 * w * x0 + 3 * vy0)
    z = z0 * c + vz0 / w * s
    vz = -z0 * w * s + vz0 * c
    return np.array([x, vx, y, vy, z, vz])


def central_jacobian(f, x, h):
    """∂f/∂x (len f(x), len x) by central differences with step `h`, column by column."""
    x = np.asarray(x, dtype=float)
    cols = []
    for j in range(x.size):
        e = np.zeros(x.size)
        e[j] = h
        cols.append((np.asarray(f(x + e)) - np.asarray(f(x - e))) / (2 * h))
    return np.stack(cols, axis=1)
