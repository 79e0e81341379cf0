"""Made docs/images/overview_and_camera.png (docs/bullet.md): the overview camera next to the
zone camera's frame of C_c at an LC that sees a cube, enlarged.

    PYTHONPATH=. .venv/bin/python docs/images/make_pictures.py
"""

import numpy as np
from PIL import Image

from bullet_sim.conveyor_world import BulletConveyor
from bullet_sim.overview import OverviewCamera

DN, LC, PA = 0, 1, 2

world = BulletConveyor(image_size=(128, 24))
camera = OverviewCamera(world, 480, 320)
for action in (DN, DN, DN, DN, PA, DN, DN, DN, DN):
    world.step(action)
for _ in range(60):  # look until the camera sees a cube in C_c
    result = world.step(LC)
    if result.perceptions[0]:
        break
zone = result.info["image"]
overview = camera.render()
height = int(zone.shape[0] * overview.shape[1] / 2 / zone.shape[1])
zone_big = np.asarray(Image.fromarray(zone).resize((overview.shape[1] // 2, height), Image.NEAREST))
pane = np.full((overview.shape[0], overview.shape[1] // 2, 3), 236, np.uint8)
top = (overview.shape[0] - height) // 2
pane[top : top + height] = zone_big
Image.fromarray(np.concatenate([overview, pane], 1)).save("docs/images/overview_and_camera.png")
world.close()
