"""v22 step 4: per prior, SR(hybrid) - SR(better branch by mean) per density, min over densities."""
import json, sys
import numpy as np
sys.path.insert(0, "/work/main")
from vorl_trl.evaluation.aggregate import summarize
R = sys.argv[1] if len(sys.argv) > 1 else "/work/runs/prior22"
Ds = [int(d) for d in (sys.argv[2].split(",") if len(sys.argv) > 2 else ["32", "64", "128"])]
table = {}
for D in Ds:
    s = {k: np.array(v) for k, v in json.load(open(f"{R}/D{D}.json"))["success"].items()}
    a, r = s[f"A_D{D}"], s[f"R_D{D}"]
    best, bl = (a, "A*") if a.mean() >= r.mean() else (r, "RL")
    print(f"D={D}: A* {a.mean():.3f} RL {r.mean():.3f}")
    for k, h in s.items():
        if not k.startswith("p"):
            continue
        P = k.split("_")[0][1:]
        d = summarize(h - best)
        da = summarize(h - a); dr = summarize(h - r)
        table.setdefault(P, {})[D] = d["mean"]
        print(f"  prior {P:>5}: H {h.mean():.3f}  - {bl} {d['mean']:+.3f} [{d['mean']-d['ci95']:+.3f}, {d['mean']+d['ci95']:+.3f}]"
              f"   vs A* {da['mean']:+.3f}  vs RL {dr['mean']:+.3f} [{dr['mean']-dr['ci95']:+.3f}, {dr['mean']+dr['ci95']:+.3f}]")
print("min over D:")
for P, v in table.items():
    if len(v) == len(Ds):
        print(f"  prior {P:>5}: {min(v.values()):+.3f}")
