import json, numpy as np, torch, torchvision, sys
from PIL import Image
torch.set_num_threads(2)
import os
root=os.environ.get('DEMO_OUT','reloc-out/demo')
out=os.environ.get('FEATURES','/tmp/px')
os.makedirs(out,exist_ok=True)
ds=json.load(open(f'{root}/world/dataset/dataset.json'))
sy=json.load(open(f'{root}/synth-ood/dataset.json'))
views={v['name']:v for v in json.load(open(f'{root}/synth-ood/views.json'))}
items=[]
for f in ds['frames']:
    items.append((f['name'],f'{root}/world/dataset/'+f['image'],f['split'],f['world_from_cam']))
for f in sy['frames']:
    if views[f['name']]['usable']:
        items.append((f['name'],f'{root}/synth-ood/'+f['image'],'synth',f['world_from_cam']))
print(len(items))
m=torchvision.models.mobilenet_v2()
m.load_state_dict(torch.load(os.environ.get('RELOC_WEIGHTS','../shared/weights')+'/mobilenet_v2-b0353104.pth'))
m.eval()
mean=torch.tensor([0.485,0.456,0.406]).view(1,3,1,1); std=torch.tensor([0.229,0.224,0.225]).view(1,3,1,1)
f16=[];f18=[]
B=32
with torch.no_grad():
  for i in range(0,len(items),B):
    x=torch.stack([torch.from_numpy(np.asarray(Image.open(p).convert('RGB'))).permute(2,0,1).float()/255 for _,p,_,_ in items[i:i+B]])
    x=torch.nn.functional.interpolate(x,size=(180,320),mode='bilinear',align_corners=False)
    x=(x-mean)/std
    h=m.features[:17](x); f16.append(h.half().numpy()); f18.append(m.features[17:](h).half().numpy())
    if i%320==0: print(i,flush=True)
np.save(out+'/f16.npy',np.concatenate(f16)); np.save(out+'/f18.npy',np.concatenate(f18))
json.dump([(a,c,d) for a,_,c,d in items],open(out+'/items.json','w'))
