import sys, numpy as np
from scipy.ndimage import gaussian_filter
def logit(p):
    p=np.clip(p.astype(np.float64),1e-7,1-1e-7); return np.log(p/(1-p))
for d in sys.argv[1:]:
    fat=np.load(f'/work/main/work/suite-runs-now/{d}/{d}.fused.npz')
    thin=np.load(f'work/g_ls005_t12/{d}.npz')
    mask=fat['target_mask']
    zf=logit(fat['hilbert']); zt=logit(thin['hilbert'])
    known=(fat['hilbert']!=0.5)&(thin['hilbert']!=0.5)&mask
    out=[]
    for s in (0.0,1.0,1.5,2.0):
        zb=gaussian_filter(zt,s,mode='nearest',truncate=4.0) if s else zt
        x,y=zb[known],zf[known]
        w=(x@y)/(x@x); r=np.corrcoef(x,y)[0,1]
        # agreement of the 0.6 region
        a=(w*x>np.log(1.5)); b=(y>np.log(1.5)); iou=(a&b).sum()/max((a|b).sum(),1)
        out.append(f"s{s}: w {w:.2f} r {r:.3f} iou {iou:.2f}")
    print(d, " | ".join(out), flush=True)
