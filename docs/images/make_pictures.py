import numpy as np
from PIL import Image
from bullet_sim.conveyor_world import BulletConveyor
from bullet_sim.overview import OverviewCamera
from habitbench.video import overlay
w = BulletConveyor(image_size=(128, 24))
cam = OverviewCamera(w, 480, 320)
# a frame with the arm mid-sweep is not reachable through step(); show the frame after a push
seq = [0, 0, 0, 0, 2, 0, 0, 0, 0]
total = 0.0
frames = []
for i, a in enumerate(seq):
    r = w.step(a); total += r.reward
    frames.append(overlay(cam.render(), i, "mf", w.actions[a], total))
Image.fromarray(frames[4]).save("docs/images/overview.png")
for _ in range(60):  # look until the camera sees a cube in C_c
    r = w.step(1)
    if r.perceptions[0]:
        break
zone = r.info["image"]
ov = cam.render()
zh = int(zone.shape[0] * ov.shape[1] / 2 / zone.shape[1])
zone_big = np.asarray(Image.fromarray(zone).resize((ov.shape[1] // 2, zh), Image.NEAREST))
pane = np.full((ov.shape[0], ov.shape[1] // 2, 3), 236, np.uint8)
y0 = (ov.shape[0] - zh) // 2
pane[y0:y0 + zh] = zone_big
Image.fromarray(np.concatenate([ov, pane], 1)).save("docs/images/overview_and_camera.png")
w.close()
