import sys, torch
from vorl_trl.integrity import load_verified, save_atomic
paths, out = sys.argv[1:-1], sys.argv[-1]
cks = [load_verified(p) for p in paths]
avg = {k: torch.stack([c["policy"][k].float() for c in cks]).mean(0) for k in cks[-1]["policy"]}
res = {k: v for k, v in cks[-1].items() if k not in ("optimizer", "digest")}
res["policy"] = avg; res["averaged_from"] = [c["frames"] for c in cks]
save_atomic(res, out); print(out, res["averaged_from"])
