"""Writes the example models of examples/ (run from the repo root: python3 examples/make_examples.py).

pendulum.json     the inclined-rail pendulum of docs/plant.md alone: force F (N) -> θ (rad),
                  minimal 2nd-order model [θ−α, θ̇], ZOH at 20 ms (needs numpy, scipy).
pendulum_ct.json  the same, continuous time.
mimo.json         two carts coupled by springs, both forces in, both positions out, lightly
                  damped, ZOH at 20 ms with a small spring to ground so there is no pole at z = 1.
"""
import json
import numpy as np
from scipy.signal import cont2discrete

g, M, m, l, alpha, h = 9.81, 0.235, 0.056, 0.5, 0.18, 0.02
J = m * l**2 / 3
Jp = J + m * l**2
c = np.cos(alpha)
den = Jp - (m * l * c) ** 2 / (M + m)
# φ̈ = (m g l φ − (m l cos α/(M+m)) F) / (J' − (m l cos α)²/(M+m))
A = np.array([[0.0, 1.0], [m * g * l / den, 0.0]])
B = np.array([[0.0], [-(m * l * c / (M + m)) / den]])
C = np.array([[1.0, 0.0]])
D = np.array([[0.0]])

def dump(path, a, b, cc, d, dt):
    obj = {"a": a.tolist(), "b": b.tolist(), "c": cc.tolist(), "d": d.tolist()}
    if dt is not None:
        obj["dt"] = dt
    with open(path, "w") as f:
        json.dump(obj, f, indent=1)
        f.write("\n")

dump("examples/pendulum_ct.json", A, B, C, D, None)
Ad, Bd, Cd, Dd, _ = cont2discrete((A, B, C, D), h, method="zoh")
dump("examples/pendulum.json", Ad, Bd, Cd, Dd, h)
print("pendulum: θ/F = %.4f/(s² − %.3f), discrete poles %s" % (B[1, 0], A[1, 0], np.linalg.eigvals(Ad)))

# Two carts (1 kg, 0.5 kg), coupling spring 40 N/m, springs to ground 5 and 2 N/m, light damping.
m1, m2, k1, k2, kc, b1, b2 = 1.0, 0.5, 5.0, 2.0, 40.0, 0.05, 0.02
A2 = np.array([[0, 0, 1, 0], [0, 0, 0, 1],
               [-(k1 + kc) / m1, kc / m1, -b1 / m1, 0],
               [kc / m2, -(k2 + kc) / m2, 0, -b2 / m2]])
B2 = np.array([[0, 0], [0, 0], [1 / m1, 0], [0, 1 / m2]])
C2 = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
D2 = np.zeros((2, 2))
Ad2, Bd2, Cd2, Dd2, _ = cont2discrete((A2, B2, C2, D2), h, method="zoh")
dump("examples/mimo.json", Ad2, Bd2, Cd2, Dd2, h)
print("mimo: discrete poles", np.linalg.eigvals(Ad2))

# closed_loop.csv: 60 s at 20 ms of the 4th-order lightly damped plant of bench/ssarx_sim.py
# under output feedback with a white reference (a closed-loop record for `washout identify`).
sys_path = __import__("sys").path
sys_path.insert(0, "bench")
import ssarx_sim  # noqa: E402

u_cl, y_cl = ssarx_sim.simulate(ssarx_sim.PLANT4, 3000, seed=2026)
with open("examples/closed_loop.csv", "w") as f:
    f.write("t,u,y\n")
    for k in range(len(u_cl)):
        f.write(f"{k * h:.2f},{u_cl[k]:.10g},{y_cl[k]:.10g}\n")
print("closed_loop.csv: true plant poles", np.sort_complex(ssarx_sim.PLANT4.plant_poles()))
