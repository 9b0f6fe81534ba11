"""CenSure+SIFT repeatability between paper-4m2 mapping frames with OpenCV itself
(`pip install opencv-contrib-python-headless mcap mcap-protobuf-support foxglove-schemas-protobuf`),
from the repository root after `koala synth` wrote out/p4: keypoint extent (69..562 x 69..410 px),
and shared keypoints / descriptor cosine distance for frames 13.3, 26.7 and 53.3 mm apart.
"""
import cv2, numpy as np, math, collections
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
imgs = {}; poses = {}
want = set(range(20000, 20400))
with open('out/p4/map.mcap','rb') as f:
    r = make_reader(f, decoder_factories=[DecoderFactory()])
    for sch, ch, msg, dec in r.iter_decoded_messages(topics=['/camera/image','/camera/pose_exact']):
        if msg.sequence not in want: continue
        if ch.topic == '/camera/image':
            imgs[msg.sequence] = cv2.imdecode(np.frombuffer(dec.data, np.uint8), cv2.IMREAD_COLOR) if hasattr(dec,'format') else None
        else:
            p = dec.pose; q = p.orientation
            poses[msg.sequence] = (p.position.x, p.position.y, math.degrees(math.atan2(2*(q.w*q.z+q.x*q.y), 1-2*(q.y*q.y+q.z*q.z))))
        if msg.sequence > max(want): break
ks = sorted(imgs)
print(len(ks), ks[:5], [poses[k] for k in ks[:3]], imgs[ks[0]].shape if imgs[ks[0]] is not None else None)
star = cv2.xfeatures2d.StarDetector_create(responseThreshold=9)
sift = cv2.SIFT_create()
pts = collections.Counter()
feats = {}
for k in ks[:200:2]:
    g = cv2.cvtColor(imgs[k], cv2.COLOR_BGR2GRAY)
    kp = star.detect(g); kp, d = sift.compute(g, kp)
    feats[k] = (kp, d)
    for p in kp: pts[(int(p.pt[0]), int(p.pt[1]))] += 1
print('kps/frame', np.mean([len(v[0]) for v in feats.values()]))
print('most common pixel positions', pts.most_common(10))
a, b = ks[0], ks[4]
(ka, da), (kb, db) = feats[a], feats[b]
m = cv2.BFMatcher(cv2.NORM_L2).match(db, da)
src = np.float32([kb[x.queryIdx].pt for x in m]); dst = np.float32([ka[x.trainIdx].pt for x in m])
M, inl = cv2.estimateAffinePartial2D(src, dst, ransacReprojThreshold=3.0)
print('pair', poses[a], poses[b], 'inliers', int(inl.sum()), M)
allx = np.array([p.pt[0] for v in feats.values() for p in v[0]]); ally = np.array([p.pt[1] for v in feats.values() for p in v[0]])
print('x range', allx.min(), allx.max(), 'y range', ally.min(), ally.max())
# same-direction consecutive map frames (13.4 mm = 4 frames at 60 Hz): match fraction
for gap in [2, 4, 8]:
    a, b = ks[0], ks[gap]
    (ka, da), (kb, db) = feats[a], feats[b]
    m = cv2.BFMatcher(cv2.NORM_L2).match(db, da)
    src = np.float32([kb[x.queryIdx].pt for x in m]); dst = np.float32([ka[x.trainIdx].pt for x in m])
    M, inl = cv2.estimateAffinePartial2D(src, dst, ransacReprojThreshold=2.0)
    good = [x for x, i in zip(m, inl.ravel()) if i]
    dd = [1 - float(np.dot(da[x.trainIdx], db[x.queryIdx]) / np.linalg.norm(da[x.trainIdx]) / np.linalg.norm(db[x.queryIdx])) for x in good]
    print('gap', gap*2, 'frames, dx %.1f mm' % (1000*(poses[b][0]-poses[a][0])), 'inliers', len(good), 'cosine dist of inliers median %.3f, <0.1: %d' % (np.median(dd), sum(d < 0.1 for d in dd)))
