# Signed yaw error of predictions against the exact poses, by heading: .venv/bin/python signed_yaw.py PRED.csv DATASET.mcap...
# (needs the koala Python package: pip install ./python)
import csv, math, sys, koala
pred = {}
for r in csv.DictReader(open(sys.argv[1])):
    if r['predicted'] == '1':
        pred[(r['run'], int(r['index']))] = (float(r['x_m']), float(r['y_m']), float(r['yaw_rad']))
rows = []
for path in sys.argv[2:]:
    run = path.split('/')[-1].split('.')[0]
    ps = koala.Dataset(path).poses()
    for idx, ex in zip(ps['index'], ps['exact']):
        p = pred.get((run, int(idx)))
        if p is None: continue
        d = (p[2] - ex[2] + math.pi) % (2 * math.pi) - math.pi
        rows.append((ex[2], math.degrees(d)))
import statistics as st
print("n", len(rows), "mean signed", st.mean(r[1] for r in rows), "mean abs", st.mean(abs(r[1]) for r in rows))
# by heading bins
bins = {}
for h, d in rows:
    b = int(((math.degrees(h) % 360) // 45))
    bins.setdefault(b, []).append(d)
for b in sorted(bins):
    v = bins[b]; print(f"heading {b*45:3d}-{b*45+45:3d}: n={len(v):4d} mean signed {st.mean(v):+.3f}  sd {st.pstdev(v):.3f}")
