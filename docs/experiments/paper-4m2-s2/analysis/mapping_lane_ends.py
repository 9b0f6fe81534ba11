"""The first mapping poses of out/p4/map.mcap (every 50th message, 2nd frame of 60 Hz): shows each
lane-end U-turn taking about 100 messages (200 frames, 3.3 s). Run with .venv/bin/python from the
repository root."""
import math
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
P=[]
with open('out/p4/map.mcap','rb') as f:
    r = make_reader(f, decoder_factories=[DecoderFactory()])
    for sch, ch, msg, dec in r.iter_decoded_messages(topics=['/camera/pose_exact']):
        q=dec.pose.orientation
        P.append((msg.sequence, dec.pose.position.x, dec.pose.position.y, math.degrees(math.atan2(2*(q.w*q.z+q.x*q.y),1-2*(q.y*q.y+q.z*q.z)))))
        if len(P)>1400: break
for i in range(0, len(P), 50): print(P[i])
