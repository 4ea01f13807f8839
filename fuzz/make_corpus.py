#!/usr/bin/env python3
"""Seed fuzz/corpus/<target>/ from the real files in $RELOC_DATA (default ../../shared/data).

The corpora are not committed (fuzz/corpus is gitignored); run this before `cargo fuzz run`.
Binary COLMAP seeds are written from a truncated copy of the maupertuis text model.
"""
import os
import struct
import sys
from pathlib import Path

here = Path(__file__).resolve().parent
data = Path(os.environ.get("RELOC_DATA", here / ".." / ".." / "shared" / "data"))
if not data.is_dir():
    sys.exit(f"no real data at {data}: set RELOC_DATA")
corpus = here / "corpus"


def put(target, name, payload):
    d = corpus / target
    d.mkdir(parents=True, exist_ok=True)
    (d / name).write_bytes(payload)


def head(path, n):
    return b"".join(Path(path).read_bytes().splitlines(keepends=True)[:n])


# nvm
put("nvm", "aachen", (data / "nvm/aachen-sample/aachen_cvpr2018_db.nvm").read_bytes())
put("nvm", "r9t", b"NVM_V3_R9T FixedK 500 320 501 240\n1\nb.jpg 200 0 -1 0 1 0 0 0 0 1 2 -1 -3 0 0\n"
    b"1\n1 2 5 10 20 30 1 0 7 10 20\n0\n")

# colmap text: keep 2 images with 40 observations each, 40 points
rec = data / "colmap/maupertuis/reconstruction"
cams_txt = (rec / "cameras.txt").read_bytes()
img_lines = [l for l in (rec / "images.txt").read_bytes().splitlines() if not l.startswith(b"#")]
imgs = []
for k in range(0, 4, 2):
    pts = img_lines[k + 1].split()[: 3 * 40]
    imgs.append((img_lines[k], b" ".join(pts)))
imgs_txt = b"".join(a + b"\n" + b + b"\n" for a, b in imgs)
pts_txt = b"".join(l + b"\n" for l in (rec / "points3D.txt").read_bytes().splitlines()
                   if not l.startswith(b"#"))
pts_lines = pts_txt.splitlines()[:40]
put("colmap_txt", "cameras", b"\x00" + cams_txt)
put("colmap_txt", "images", b"\x01" + imgs_txt)
put("colmap_txt", "points3D", b"\x02" + b"\n".join(pts_lines) + b"\n")
put("colmap_txt", "opencv", b"\x00" + b"2 OPENCV 100 50 80 81 50 25 0.1 -0.01 0.001 0.002\n")

# colmap binary, from the same text
models = {"SIMPLE_PINHOLE": (0, 3), "PINHOLE": (1, 4), "OPENCV": (4, 8)}
b = bytearray(struct.pack("<Q", 1))
for l in cams_txt.splitlines():
    if l.startswith(b"#") or not l.strip():
        continue
    t = l.split()
    mid, n = models[t[1].decode()]
    b += struct.pack("<iiQQ", int(t[0]), mid, int(t[2]), int(t[3]))
    b += struct.pack("<" + "d" * n, *map(float, t[4:4 + n]))
put("colmap_bin", "cameras", b"\x00" + bytes(b))
b = bytearray(struct.pack("<Q", len(imgs)))
for a, p in imgs:
    t = a.split()
    b += struct.pack("<i7di", int(t[0]), *map(float, t[1:8]), int(t[8]))
    b += t[9] + b"\0"
    p = p.split()
    b += struct.pack("<Q", len(p) // 3)
    for j in range(0, len(p), 3):
        b += struct.pack("<ddq", float(p[j]), float(p[j + 1]), int(p[j + 2]))
put("colmap_bin", "images", b"\x01" + bytes(b))
b = bytearray(struct.pack("<Q", len(pts_lines)))
for l in pts_lines:
    t = l.split()
    b += struct.pack("<Q3d3Bd", int(t[0]), *map(float, t[1:4]), *map(int, t[4:7]), float(t[7]))
    tr = t[8:]
    b += struct.pack("<Q", len(tr) // 2)
    for j in range(0, len(tr), 2):
        b += struct.pack("<ii", int(tr[j]), int(tr[j + 1]))
put("colmap_bin", "points3D", b"\x02" + bytes(b))

# colmap depth maps
put("colmap_depth", "4x3", b"4&3&1&" + struct.pack("<12f", *[0.5 * i for i in range(12)]))
put("colmap_depth", "1x1", b"1&1&1&" + struct.pack("<f", 2.0))

# cambridge lists: headers, the corrupt GreatCourt row, Street's non-unit quaternions
put("cambridge_list", "kings", head(data / "cambridge/KingsCollege/dataset_train.txt", 30))
gc = (data / "cambridge/GreatCourt/dataset_train.txt").read_bytes().splitlines(keepends=True)
put("cambridge_list", "greatcourt", b"".join(gc[:3] + gc[1465:1475]))
put("cambridge_list", "street", head(data / "cambridge/Street/dataset_test.txt", 40))

# 7-Scenes poses: space separated, and the original tab/CRLF format
put("sevenscenes_pose", "redkitchen", (data / "7scenes/redkitchen/seq-01/frame-000000.pose.txt").read_bytes())
put("sevenscenes_pose", "stairs", (data / "7scenes/stairs-sample/seq-01/frame-000000.pose.txt").read_bytes())
print(f"corpus seeded under {corpus}")

# kapture: the stairs sample's sensors/, rigs/, trajectories/, records_camera text joined by
# \x1e (the kapture target splits its input there)
ks = data / "kapture/7scenes-stairs/sensors"
parts = [(ks / f).read_bytes() for f in ["sensors.txt", "rigs.txt", "trajectories.txt", "records_camera.txt"]]
put("kapture", "stairs", b"\x1e".join(parts))
put("kapture", "stairs-head", b"\x1e".join(head(ks / f, 4) for f in ["sensors.txt", "rigs.txt", "trajectories.txt", "records_camera.txt"]))

# hloc pairs: query/db lines as hloc writes them
put("hloc_pairs", "netvlad", b"# pairs\nseq-04/frame-000000.color.png seq-01/frame-000002.color.png\n"
    b"seq-04/frame-000000.color.png seq-02/frame-000001.color.png\nq.png\tdb.png\n")
