"""Summarise a paired run dir: per D, SR of each method and hybrid - better-mean branch (95 % t CI)."""
import json, sys
import numpy as np
from scipy import stats

def ci(d):
    d = np.asarray(d, float); n = len(d); m = d.mean()
    h = stats.t.ppf(0.975, n - 1) * d.std(ddof=1) / np.sqrt(n) if n > 1 and d.std() > 0 else 0.0
    return f"{m:+.3f} [{m - h:+.3f}, {m + h:+.3f}]"

def table(files_by_d, h, a, r):
    for D, files in files_by_d.items():
        s = {}
        for f in files:
            s.update({k: np.array(v, float) for k, v in json.load(open(f))["success"].items()})
        better = a if s[a].mean() >= s[r].mean() else r
        print(f"D={D}: " + " ".join(f"{k} {v.mean():.3f}" for k, v in s.items())
              + f" | {h}-{better}: {ci(s[h] - s[better])} | {h}-{a}: {ci(s[h] - s[a])} | {h}-{r}: {ci(s[h] - s[r])}")

if __name__ == "__main__":
    R, h, a, r, pattern = sys.argv[1:6]
    table({D: [f"{R}/{p}_D{D}.json" for p in pattern.split(",")] for D in (32, 64, 128)}, h, a, r)
