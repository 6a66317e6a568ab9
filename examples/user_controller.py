"""Fly the paper's team with a controller written here, through slung's public API only.

The controller keeps the paper's allocation, position and attitude layers and replaces the
load law with a plain PD on the load error (no integral action, no jerk feed-forward): a
dozen lines. Run it with ``python examples/user_controller.py``; it prints the load error of
both controllers over 6 s of the smooth-start spiral and saves the first figure.
"""

import numpy as np

import slung
from slung.control import Hierarchical, LoadOut

E3 = np.array([0.0, 0.0, 1.0])  # numpy: a jax array made here, before slung's first run, would be float32


def pd_load_law(ref, s, p, mem, accel=None, sign=1.0):
    """u_L = m_L (g e3 + ddx_Ld) - k_p e - k_d de, N; derivatives from the design model ddx_e = nu_L / m_L."""
    x_Ld, v_Ld, a_Ld, j_Ld, s_Ld = ref
    kp, kd = 9.0, 3.5
    e, de = s.x_L - x_Ld, s.v_L - v_Ld
    nu = -kp * e - kd * de
    dnu = -kp * de - kd * nu / p.m_L
    ddnu = -kp * nu / p.m_L - kd * dnu / p.m_L
    u_L = p.m_L * (p.g * E3 + a_Ld) + nu
    return LoadOut(u_L, p.m_L * j_Ld + dnu, p.m_L * s_Ld + ddnu, e, de)


def main(duration: float = 6.0):
    sc = slung.scenarios.get("paper-smooth").updated(**{"sim.duration": duration})
    mine = slung.simulate(sc, controller=Hierarchical(load=pd_load_law))
    paper = slung.simulate(sc)
    for name, r in (("PD load law", mine), ("paper", paper)):
        e = r.metrics["load_error"]["all"]
        print(f"{name:12s} status {r.status}, load error max {e['max'] * 1e3:.2f} mm, RMS {e['rms'] * 1e3:.2f} mm")
    mine.plot()["load_position"].savefig("user_controller_load.png")
    return mine, paper


if __name__ == "__main__":
    main()
