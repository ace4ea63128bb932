#!/usr/bin/env python3
"""Draws the last scene of a `cogctl export --format mcap` file, seen from
above, as the tests decode it (clients/cogctl/tests/mcap_reader.py: the
mcap project's readers): each node's box footprint in its colour with its
label, the edges, and each robot's frame (its x axis) from /tf.

    python3 scripts/mcap_picture.py FILE.mcap OUT.png [--size 1000]
"""

import argparse
import json
import subprocess
import sys
from pathlib import Path

from PIL import Image, ImageDraw

READER = Path(__file__).resolve().parent.parent / "clients/cogctl/tests/mcap_reader.py"


def xyz(v):
    return [v.get("x", 0.0), v.get("y", 0.0), v.get("z", 0.0)]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("mcap", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--size", type=int, default=1000, help="the picture's width in pixels")
    a = ap.parse_args()
    lines = subprocess.run([sys.executable, str(READER), str(a.mcap)], check=True,
                           capture_output=True, text=True).stdout.splitlines()
    messages = [json.loads(l) for l in lines]
    scene = [m for m in messages if m["topic"] == "/cograph/map"][-1]["scene"]
    frames = [m for m in messages if m["topic"] == "/tf"][-1]["message"].get("transforms", [])
    boxes = [e for e in scene.values() if e.get("cubes")]
    xs = [xyz(b["cubes"][0]["pose"]["position"])[0] for b in boxes] + [xyz(f.get("translation", {}))[0] for f in frames]
    ys = [xyz(b["cubes"][0]["pose"]["position"])[1] for b in boxes] + [xyz(f.get("translation", {}))[1] for f in frames]
    lo_x, hi_x, lo_y, hi_y = min(xs) - 1, max(xs) + 1, min(ys) - 1, max(ys) + 1
    scale = a.size / max(hi_x - lo_x, hi_y - lo_y)
    w, h = int((hi_x - lo_x) * scale), int((hi_y - lo_y) * scale) + 30
    img = Image.new("RGB", (w, h), (24, 26, 30))
    d = ImageDraw.Draw(img, "RGBA")

    def px(x, y):
        return ((x - lo_x) * scale, h - 30 - (y - lo_y) * scale)

    edges = scene.get("edges", {}).get("lines", [{}])[0].get("points", [])
    for p, q in zip(edges[::2], edges[1::2]):
        d.line([px(*xyz(p)[:2]), px(*xyz(q)[:2])], fill=(200, 200, 200, 120), width=1)
    for b in boxes:
        c = b["cubes"][0]
        (x, y, _), (sx, sy, _) = xyz(c["pose"]["position"]), xyz(c["size"])
        col = c.get("color", {})
        rgb = tuple(int(255 * col.get(k, 0.0)) for k in "rgb")
        d.rectangle([px(x - sx / 2, y + sy / 2), px(x + sx / 2, y - sy / 2)], fill=rgb + (150,), outline=rgb + (255,))
        label = b.get("texts", [{}])[0].get("text", "")
        d.text(px(x, y), label, fill=(255, 255, 255, 230), anchor="mm")
    for f in frames:
        x, y, _ = xyz(f.get("translation", {}))
        r = f.get("rotation", {})
        import math
        yaw = 2 * math.atan2(r.get("z", 0.0), r.get("w", 1.0))
        d.line([px(x, y), px(x + math.cos(yaw), y + math.sin(yaw))], fill=(255, 80, 80, 255), width=3)
        d.ellipse([px(x - 0.15, y + 0.15), px(x + 0.15, y - 0.15)], outline=(255, 80, 80, 255), width=2)
        d.text(px(x, y - 0.35), f["child_frame_id"], fill=(255, 120, 120, 255), anchor="mm")
    d.text((8, h - 22), f"{len(boxes)} nodes, {len(edges) // 2} edges, {len(frames)} robot frames; 1 m = {scale:.0f} px",
           fill=(220, 220, 220, 255))
    img.save(a.out)
    print(f"{a.out}: {w}x{h}")


if __name__ == "__main__":
    main()
