"""Predictions at the lane ends and their errors: run from the repository root with the
reference readers (`.venv/bin/python docs/experiments/paper-4m2-s2/analysis/predictions_at_lane_ends.py`)
after the README's censure-sift `--frame-step 2` run wrote out/run-p4-censure/predictions.csv.
"""
import csv, math
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
errs=[]; edge=0; tot=0
for run in ['eval-4m2-a','eval-4m2-b','eval-4m2-c','eval-4m2-d']:
    truth={}
    with open(f'out/p4/{run}.mcap','rb') as f:
        r = make_reader(f, decoder_factories=[DecoderFactory()])
        for sch, ch, msg, dec in r.iter_decoded_messages(topics=['/camera/pose_exact']):
            truth[msg.sequence]=(dec.pose.position.x, dec.pose.position.y)
    for r in csv.DictReader(open('out/run-p4-censure/predictions.csv')):
        if r['run']!=run or r['predicted']!='1': continue
        x,y=float(r['x_m']),float(r['y_m']); t=truth[int(r['index'])]
        tot+=1; edge += (x<0.05 or x>1.95); errs.append(math.hypot(x-t[0],y-t[1]))
errs.sort()
print('predictions', tot, 'at lane ends', edge, 'min err', errs[0], 'p5', errs[len(errs)//20], 'median', errs[len(errs)//2])
