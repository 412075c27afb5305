"""Specimens A, B, C of Table 2, derived from Table 1 (calibrated on A) by the geometric laws.

Scaling from A (area A_A = L_A w_A, thickness h_A) to a strip of area A and thickness h:
* R_p = rho_m h / A                           (3.1)  -> R_p  * (A_A / A) * (h / h_A)
* R_s = rho_s delta_s / A, C = eps_s A / delta_s (3.3) -> r_0 * (A_A / A), C_0 * (A / A_A)
  (the solvent depth delta_s is a property of the material, not of the planform);
  r_1, c_1, beta_r, beta_c are intensive (they describe the migration kinetics).
* k_y: the uniform load of Fig. 17 has an intensity proportional to the current per
  unit length, q = kappa_q Delta_i / L, and the cantilever tip is q L^4 / (8 E I)
  with I = w h^3 / 12 (3.21)-(3.23); so k_y = Delta_y / Delta_i scales as
  L^3 / (w h^3) (docs/model.md, "Specimens").
* The bending mode frequency follows from E, rho, L, h (Euler-Bernoulli).
"""
from __future__ import annotations

from typing import Dict

from .parameters import IPMCParams

SPECIMEN_A = IPMCParams()

# Table 2: length, width, thickness (m).
TABLE_2: Dict[str, tuple] = {
    "A": (0.04, 0.01, 200e-6),
    "B": (0.02, 0.01, 200e-6),
    "C": (0.01, 0.01, 200e-6),
}


def scaled_from(reference: IPMCParams, L: float, w: float, h: float) -> IPMCParams:
    """Carry a calibrated parameter set to another geometry via (3.1), (3.3) and beam theory."""
    area_ratio = (L * w) / (reference.L * reference.w)  # A / A_ref
    thick_ratio = h / reference.h
    # k_y = y_tip / Delta_i with y_tip = q L^4 / (8 E I), q proportional to Delta_i / L,
    # I = w h^3 / 12, and Delta_i proportional to the area (the conductances scale with A).
    ky_ratio = (L / reference.L) ** 3 / ((w / reference.w) * thick_ratio**3)
    return reference.replace(
        L=L,
        w=w,
        h=h,
        R_p=reference.R_p * thick_ratio / area_ratio,  # (3.1)
        r_0=reference.r_0 / area_ratio,  # (3.3)
        C_0=reference.C_0 * area_ratio,  # (3.3)
        k_y=reference.k_y * ky_ratio,
    )


def specimen(name: str) -> IPMCParams:
    """Parameter set of specimen 'A', 'B' or 'C' (Table 2)."""
    key = str(name).strip().upper()
    if key not in TABLE_2:
        raise ValueError(f"specimen {name!r} is unknown; choose one of {', '.join(TABLE_2)}")
    L, w, h = TABLE_2[key]
    return scaled_from(SPECIMEN_A, L, w, h)


