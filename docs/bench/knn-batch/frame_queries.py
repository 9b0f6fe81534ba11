#!/usr/bin/env python3
"""The rows of a full koala map and frame-like queries for `koala bench knn` (session 28).

Usage: frame_queries.py MAP.koalamap ROWS.npy QUERIES.npy
MAP: a full map of the 6 x 6 m corner (docs/experiments/paper-36m2-seg.md builds one).
ROWS: every descriptor of the map. QUERIES: 2000 queries, frame by frame: the map points inside
50 random frame footprints (49.5 x 28 mm), each descriptor plus N(0, 0.03) noise per component,
so that the queries of a frame probe overlapping lists as a real frame's do.
"""
import json, struct, sys
import numpy as np
b=open(sys.argv[1],'rb').read()
hl=struct.unpack_from('<Q',b,12)[0]; pre=20
h=json.loads(b[pre:pre+hl]); n=h['keypoint_count']; dim=h['dim']
at=pre+hl
pos=np.frombuffer(b,'<f8',2*n,at).reshape(n,2); at+=16*n+4*n+8*n
d=np.frombuffer(b,'<f4',n*dim,at).reshape(n,dim)
rng=np.random.default_rng(1)
qs=[]
while sum(len(q) for q in qs)<2000:
    x0=rng.uniform(0.05,5.95); y0=rng.uniform(0.03,5.97)
    sel=np.nonzero((abs(pos[:,0]-x0)<0.0247)&(abs(pos[:,1]-y0)<0.014))[0]
    if len(sel)>=5: qs.append(d[sel]+rng.normal(0,0.03,(len(sel),dim)).astype(np.float32))
q=np.concatenate(qs)[:2000].astype('<f4')
np.save(sys.argv[2], d.astype('<f4')); np.save(sys.argv[3], q)
print(d.shape,q.shape,len(qs))
