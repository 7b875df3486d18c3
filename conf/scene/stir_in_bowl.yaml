# fluid_in_bowl with a kinematic spoon: after the pour it stirs one circle of radius 45 mm
# in 0.8 s. The spoon is a one-way collider for the fluid (moving boundary particles plus the
# SDF impulse); its impulse on the fluid is in metrics.json (body_impulse_N_s).
#   raf-sim scene=stir_in_bowl
defaults:
  - fluid_in_bowl
  - _self_
name: stir_in_bowl
description: SPH fluid poured into a bowl, then stirred by a keyframed kinematic spoon
duration: 1.4
bodies:
  spoon:
    kind: kinematic
    shape: box
    size: [0.03, 0.012, 0.1]     # bottom 35 mm above the bowl's floor at z = 0.022
    keyframes:
      - {t: 0.0, position: [0.045, 0.0, 0.085], rotation_deg: [0.0, 0.0, 0.0]}
      - {t: 0.4, position: [0.0450, 0.0000, 0.085], rotation_deg: [0.0, 0.0, 0.0]}
      - {t: 0.5, position: [0.0318, 0.0318, 0.085], rotation_deg: [0.0, 0.0, 45.0]}
      - {t: 0.6, position: [0.0000, 0.0450, 0.085], rotation_deg: [0.0, 0.0, 90.0]}
      - {t: 0.7, position: [-0.0318, 0.0318, 0.085], rotation_deg: [0.0, 0.0, 135.0]}
      - {t: 0.8, position: [-0.0450, 0.0000, 0.085], rotation_deg: [0.0, 0.0, 180.0]}
      - {t: 0.9, position: [-0.0318, -0.0318, 0.085], rotation_deg: [0.0, 0.0, 225.0]}
      - {t: 1.0, position: [-0.0000, -0.0450, 0.085], rotation_deg: [0.0, 0.0, 270.0]}
      - {t: 1.1, position: [0.0318, -0.0318, 0.085], rotation_deg: [0.0, 0.0, 315.0]}
      - {t: 1.2, position: [0.0450, -0.0000, 0.085], rotation_deg: [0.0, 0.0, 360.0]}
