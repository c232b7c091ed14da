# The table of README.md from the certificates of benchmarks/certify-hard.sh: python3 table.py [PREFIX]
import json, os, sys
prefix = sys.argv[1] if len(sys.argv) > 1 else ''
print("| entry | best_known | certified bound | gap of best_known | time (s) | nodes | root LP (vars, rows, nnz) | interior-point iterations |")
print("|---|---|---|---|---|---|---|---|")
gaps=[]
for s in ['hopper','metered']:
    d=json.load(open(os.path.join(os.path.dirname(os.path.abspath(__file__)), '../../instances/hard-%s.json'%s)))
    for k in range(12):
        f=os.path.join(os.path.dirname(os.path.abspath(__file__)), '%s%s-%d.json'%(prefix,s,k))
        if not os.path.exists(f) or os.path.getsize(f)==0: continue
        c=json.load(open(f))
        bk=d['entries'][k]['best_known']['value']
        b=c['bound']
        assert c['value'] >= bk - 1e-12
        g=max(0,(b-bk)/max(abs(b),1e-3)) if b is not None else None
        gaps.append(g)
        print("| hard-%s-%02d | %.6f | %s | %s | %.1f | %d | %d, %d, %d | %d |"%(s,k,bk,'%.6g'%b if b is not None else '-', '%.2f %%'%(100*g) if g is not None else '-', c['seconds'], c['nodes'], *c['lp_size'], c['lp_iterations']))
gs=sorted(x for x in gaps if x is not None)
if gs:
    print("\nmedian gap %.2f %%, <=1 %%: %d of %d, <=10 %%: %d, <= 5 %%: %d"%(100*gs[len(gs)//2], sum(x<=0.01 for x in gs), len(gs), sum(x<=0.1 for x in gs), sum(x<=0.05 for x in gs)))
