import json, numpy as np, torch, sys, math, time, os
out=os.environ.get('FEATURES','/tmp/px'); root=os.environ.get('DEMO_OUT','reloc-out/demo')
torch.set_num_threads(2); torch.manual_seed(0); np.random.seed(0)
items=json.load(open(out+'/items.json'))
f18=torch.from_numpy(np.load(out+'/f18.npy')).float()
f16=torch.from_numpy(np.load(out+'/f16.npy')).float() if 'ft' in sys.argv[1] else None
names=[a for a,_,_ in items]; split=np.array([b for _,b,_ in items])
T=np.array([np.array(p).reshape(4,4) for _,_,p in items]); R=T[:,:3,:3]; C=T[:,:3,3]
gem=f18.clamp(min=1e-6).pow(3).mean((2,3)).pow(1/3); gem=torch.nn.functional.normalize(gem,dim=1).numpy()
tr=np.where(split=='train')[0]; te=np.where(split=='test')[0]; sy=np.where(split=='synth')[0]
def nn_of(idx,k,exclude_self):
    s=gem[idx]@gem[tr].T
    out=[]
    for r,i in enumerate(idx):
        o=np.argsort(-s[r]); cand=[tr[j] for j in o if not(exclude_self and tr[j]==i) and np.linalg.norm(C[tr[j]]-C[i])<20][:k]
        if not cand: cand=[tr[o[1] if exclude_self else o[0]]]
        out.append(cand)
    return out
def rel(q,n):
    Rr=R[n].T@R[q]; t=R[n].T@(C[q]-C[n]); return Rr,t
def mat2q(m):
    w=math.sqrt(max(0,1+m[0,0]+m[1,1]+m[2,2]))/2; x=math.sqrt(max(0,1+m[0,0]-m[1,1]-m[2,2]))/2; y=math.sqrt(max(0,1-m[0,0]+m[1,1]-m[2,2]))/2; z=math.sqrt(max(0,1-m[0,0]-m[1,1]+m[2,2]))/2
    x=math.copysign(x,m[2,1]-m[1,2]); y=math.copysign(y,m[0,2]-m[2,0]); z=math.copysign(z,m[1,0]-m[0,1]); return np.array([w,x,y,z])
def q2mat(q):
    w,x,y,z=q/np.linalg.norm(q)
    return np.array([[1-2*(y*y+z*z),2*(x*y-z*w),2*(x*z+y*w)],[2*(x*y+z*w),1-2*(x*x+z*z),2*(y*z-x*w)],[2*(x*z-y*w),2*(y*z+x*w),1-2*(x*x+y*y)]])
def target(q,n):
    Rr,t=rel(q,n); qq=mat2q(Rr)
    if qq[0]<0: qq=-qq
    return np.concatenate([t,qq])
mode=sys.argv[2]  # real|ood
pairs=[]
K=5
trn=nn_of(tr,K,True)
for i,c in zip(tr,trn):
    for n in c: pairs.append((i,n))
if mode=='ood':
    syn=nn_of(sy,K,False)
    for i,c in zip(sy,syn):
        for n in c: pairs.append((i,n))
if mode.startswith('anchor'):
    views={v['name']:v for v in json.load(open(root+'/synth-ood/views.json'))}
    idx={a:i for i,a in enumerate(names)}
    rep=int(mode[6:] or 1)
    for i in sy:
        a=idx[views[names[i]]['anchor']]
        for _ in range(rep): pairs.append((i,a)); pairs.append((a,i))
pairs=np.array(pairs); tg=torch.tensor(np.array([target(q,n) for q,n in pairs]),dtype=torch.float32)
ten=[c[0] for c in nn_of(te,1,False)]
print('pairs',len(pairs),'test',len(te))
def angerr(Ra,Rb):
    c=(np.trace(Ra.T@Rb)-1)/2; return math.degrees(math.acos(max(-1,min(1,c))))
base=[angerr(R[n],R[q]) for q,n in zip(te,ten)]; baset=[np.linalg.norm(C[n]-C[q]) for q,n in zip(te,ten)]
print('NN median %.2f m %.2f deg'%(np.median(baset),np.median(base)))
# rel-pose statistics of train pairs vs test pairs
print('train pair rot median %.1f, test pair %.1f'%(np.median([angerr(R[n],R[q]) for q,n in pairs]),np.median(base)))
kind=sys.argv[1]
F=f16 if 'ft' in kind else f18
if 'p35' in kind: F=torch.nn.functional.adaptive_avg_pool2d(F,(3,5))
NT=F.shape[2]*F.shape[3] if 'ft' not in kind else 60
class Head(torch.nn.Module):
    def __init__(s):
        super().__init__()
        s.proj=torch.nn.Conv2d(1280,64,1)
        if kind.startswith('corr'):
            s.cp=torch.nn.Conv2d(1280,128,1); din=NT*NT+ (2*64*NT if 'cat' in kind else 0)
        else: din=2*64*NT
        if 'ft' in kind:
            import torchvision
            m=torchvision.models.mobilenet_v2(); m.load_state_dict(torch.load(os.environ.get('RELOC_WEIGHTS','../shared/weights')+'/mobilenet_v2-b0353104.pth'))
            s.tail=m.features[17:]
        s.mlp=torch.nn.Sequential(torch.nn.Linear(din,512),torch.nn.ReLU(),torch.nn.Dropout(0.1),torch.nn.Linear(512,512),torch.nn.ReLU(),torch.nn.Linear(512,7))
    def forward(s,a,b):
        if 'ft' in kind: a=s.tail(a); b=s.tail(b)
        B=a.shape[0]; parts=[]
        if kind.startswith('corr'):
            pa=torch.nn.functional.normalize(s.cp(a).flatten(2),dim=1); pb=torch.nn.functional.normalize(s.cp(b).flatten(2),dim=1)
            parts.append(torch.einsum('bci,bcj->bij',pa,pb).flatten(1)*5)
        if not kind.startswith('corr') or 'cat' in kind:
            parts.append(torch.relu(s.proj(a)).flatten(1)); parts.append(torch.relu(s.proj(b)).flatten(1))
        o=s.mlp(torch.cat(parts,1)); return o[:,:3], torch.nn.functional.normalize(o[:,3:]+torch.tensor([1.,0,0,0]),dim=1)
F=f16 if 'ft' in kind else f18
if 'p35' in kind: F=torch.nn.functional.adaptive_avg_pool2d(F,(3,5))
NT=F.shape[2]*F.shape[3]
h=Head(); opt=torch.optim.Adam(h.parameters(),lr=float(sys.argv[4]) if len(sys.argv)>4 else 1e-3)
steps=int(sys.argv[3]); t0=time.time()
for st in range(steps):
    b=np.random.randint(0,len(pairs),32); q=pairs[b,0]; n=pairs[b,1]
    h.train(); t,qq=h(F[q],F[n]); y=tg[b]
    loss=(qq-y[:,3:]).abs().sum(1).mean()*math.exp(3)+(t-y[:,:3]).abs().sum(1).mean()
    opt.zero_grad(); loss.backward(); opt.step()
    if st%500==0: print(st,'%.3f'%loss.item(),'%.0fs'%(time.time()-t0),flush=True)
h.eval()
with torch.no_grad():
    t,qq=h(F[te],F[ten])
er=[];et=[]
for k,(q,n) in enumerate(zip(te,ten)):
    Rr=q2mat(qq[k].numpy().astype(np.float64))
    er.append(angerr(R[n]@Rr,R[q])); et.append(np.linalg.norm(C[n]+R[n]@t[k].numpy()-C[q]))
er=np.array(er);et=np.array(et)
print('%s %s: pred median %.2f m %.2f deg (NN %.2f m %.2f deg); rot-only %.2f deg ; %.0fs'%(kind,mode,np.median(et),np.median(er),np.median(baset),np.median(base),np.median(er),time.time()-t0))
