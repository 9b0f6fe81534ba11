"""Where a koala map's clusters lie: `python map_clusters.py MAP.koalamap` (numpy only).

Reproduces the README's CenSure-SIFT map numbers (clusters within 5 cm of the lane ends of the
2 m paper-4m2 floor, clusters per 10 cm strip elsewhere), reading the layout in `Map::save`.
"""
import numpy as np, json, struct, sys
b = open(sys.argv[1],'rb').read()
H = struct.unpack('<Q', b[12:20])[0]
h = json.loads(b[20:20+H]); n = h['keypoint_count']; o = 20+H
pos = np.frombuffer(b, '<f8', 2*n, o).reshape(n,2); o += 16*n
cnt = np.frombuffer(b, '<u4', n, o)
print(h['method'], n, 'stats', h['stats'])
x = pos[:,0]
print('x histogram (0..2 m, 20 bins):', np.histogram(x, bins=20, range=(-0.05,2.05))[0])
print('members', np.percentile(cnt,[50,90,99]), cnt.max())
e = (x < 0.05) | (x > 1.95)
print('within 5 cm of lane ends', int(e.sum()), 'of', n, 'inner per 10 cm strip', (~e).sum() / 19.0)
