# The tables of README.md from the certificates of benchmarks/certify-hard.sh:
#   python3 table.py [PREFIX[,PREFIX...]] [--now]
# With several prefixes, each entry's certificate is the first prefix's that exists (e.g.
# `idle300-,idle-`: the 300 s runs where there are some, else the 60 s ones).
# Every search started from its entry's best_known plan of the day and kept it as the
# incumbent, so by default the gap is that of the certificate's incumbent (the best_known
# the run saw); --now measures it against the entry's best_known in benchmarks/instances
# today (raised since by folded plans), with the same bounds.
import json, os, sys
args = [a for a in sys.argv[1:] if a != '--now']
now = '--now' in sys.argv[1:]
prefixes = (args[0] if args else '').split(',')
print("| entry | best_known | certified bound | gap of best_known | time (s) | nodes | root LP (vars, rows, nnz) | interior-point iterations |")
print("|---|---|---|---|---|---|---|---|")
gaps=[]
for s in ['hopper','metered']:
    d=json.load(open(os.path.join(os.path.dirname(os.path.abspath(__file__)), '../../instances/hard-%s.json'%s)))
    for k in range(12):
        here=os.path.dirname(os.path.abspath(__file__))
        found=[f for f in (os.path.join(here, '%s%s-%d.json'%(p,s,k)) for p in prefixes) if os.path.exists(f) and os.path.getsize(f)>0]
        if not found: continue
        f=found[0]
        c=json.load(open(f))
        known=d['entries'][k]['best_known']['value']
        bk=known if now else c['value']
        b=c['bound']
        # The certificate started from the best_known plan of its day; best_known may have
        # risen since (folded plans), but never above a certified bound.
        assert b is None or b >= known - 1e-9 * max(1.0, abs(known)), (s, k, b, known)
        g=max(0,(b-bk)/max(abs(b),1e-3)) if b is not None else None
        gaps.append(g)
        print("| hard-%s-%02d | %.6f | %s | %s | %.1f | %d | %d, %d, %d | %d |"%(s,k,bk,'%.6g'%b if b is not None else '-', '%.2f %%'%(100*g) if g is not None else '-', c['seconds'], c['nodes'], *c['lp_size'], c['lp_iterations']))
gs=sorted(x for x in gaps if x is not None)
if gs:
    print("\nmedian gap %.2f %%, <=1 %%: %d of %d, <=10 %%: %d, <= 5 %%: %d"%(100*gs[len(gs)//2], sum(x<=0.01 for x in gs), len(gs), sum(x<=0.1 for x in gs), sum(x<=0.05 for x in gs)))
