#!/usr/bin/env python3
"""How often a frame's queries probe the same IVF list (session 28; docs/compact-maps.md).

Usage: probe_overlap.py MAP.koalamap   (a full map of the 6 x 6 m corner)
Trains 2 sqrt(n) spherical k-means centroids on a 64-a-list sample (6 iterations, as koala's
auto IVF sizes them), takes the map points inside 200 random frame footprints (49.5 x 28 mm) as
a frame's queries, and prints the mean probes per distinct list at koala's compact nprobe.
"""
import json
import struct
import sys

import numpy as np
p=sys.argv[1]
b=open(p,'rb').read()
hl=struct.unpack_from('<Q',b,12)[0]; pre=20
h=json.loads(b[pre:pre+hl]); n=h['keypoint_count']; dim=h['dim']
at=pre+hl
pos=np.frombuffer(b,'<f8',2*n,at).reshape(n,2); at+=16*n+4*n+8*n
d=np.frombuffer(b,'<f4',n*dim,at).reshape(n,dim)
print(n,dim)
rng=np.random.default_rng(0)
nlist=int(round(2*np.sqrt(n))); nprobe=max(64,-(-nlist//48))
samp=d[rng.choice(n,min(n,64*nlist),replace=False)].astype(np.float32)
C=samp[rng.choice(len(samp),nlist,replace=False)].copy()
for it in range(6):
    lab=np.empty(len(samp),int)
    for i in range(0,len(samp),20000):
        lab[i:i+20000]=(samp[i:i+20000]@C.T).argmax(1)
    for l in range(nlist):
        m=samp[lab==l]
        if len(m): c=m.mean(0); C[l]=c/np.linalg.norm(c)
ratios=[]; sizes=[]
for t in range(200):
    x0=rng.uniform(pos[:,0].min()+0.05,pos[:,0].max()-0.05); y0=rng.uniform(pos[:,1].min()+0.03,pos[:,1].max()-0.03)
    sel=(abs(pos[:,0]-x0)<0.0247)&(abs(pos[:,1]-y0)<0.014)
    q=d[sel]
    if len(q)<5: continue
    pr=np.argsort(-(q@C.T),1)[:,:nprobe]
    ratios.append(pr.size/len(np.unique(pr))); sizes.append(len(q))
print("nlist",nlist,"nprobe",nprobe,"queries a frame", np.mean(sizes), "probes per distinct list: mean %.2f median %.2f"%(np.mean(ratios),np.median(ratios)))
