"""The table of a device run (run.sh): per benchmark, each build's figure in every round, the
medians, and after / before."""
import json
import statistics
import sys
from pathlib import Path

out = Path(sys.argv[1])


def rays(kind, v):
    vals = []
    for f in sorted(out.glob(f"rays_{kind}_{v}_*.json")):
        try:
            d = json.loads(f.read_text())[0]
            vals.append(d["combined"]["rays"] / d["combined"]["median_s"] * 1e-9)
        except (ValueError, IndexError, KeyError):
            pass
    return vals


def bench(v, spp):
    vals = []
    for f in sorted(out.glob(f"bench_{v}_*.md")):
        for line in f.read_text().splitlines():
            cells = [c.strip() for c in line.strip("|").split("|")]
            # | spp/frame | ms/frame | ms per spp | GPU ms per spp | Mpaths/s | ...
            if len(cells) == 7 and cells[0] == str(spp) and cells[3] not in ("–", ""):
                try:
                    vals.append(float(cells[3]))
                except ValueError:
                    pass
                break
    return vals


print((out / "machine.txt").read_text().strip() if (out / "machine.txt").exists() else "")
print()
print("| benchmark | unit | before (rounds) | after (rounds) | before median | after median | after/before |")
print("| --- | --- | --- | --- | --- | --- | --- |")
rows = [
    ("rays tray-cornell", "G rays/s", rays("tc", "before"), rays("tc", "after")),
    ("rays terrain", "G rays/s", rays("t", "before"), rays("t", "after")),
    ("bench 1080p d8, 1 spp/frame", "GPU ms/spp", bench("before", 1), bench("after", 1)),
    ("bench 1080p d8, 16 spp/frame", "GPU ms/spp", bench("before", 16), bench("after", 16)),
]
for name, unit, b, a in rows:
    fmt = lambda xs: ", ".join(f"{x:.3f}" for x in xs) or "–"
    mb = statistics.median(b) if b else None
    ma = statistics.median(a) if a else None
    ratio = f"{ma / mb:.4f}" if mb and ma else "–"
    print(f"| {name} | {unit} | {fmt(b)} | {fmt(a)} | {mb or 0:.3f} | {ma or 0:.3f} | {ratio} |")
