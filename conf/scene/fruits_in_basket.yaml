# Rigid fruits (Newton) dropped into a 3DGS-captured wicker basket on a captured table: the
# basket's and the table's collision meshes are extracted from their Gaussians and merged into
# M_static; the fruits collide with it and with each other and come to rest inside the basket.
#   raf-sim scene=fruits_in_basket
#   raf-sim scene=fruits_in_basket ablation=no_static_mesh   (they fall through onto the plane)
name: fruits_in_basket
description: six rigid fruits dropped into a 3DGS-captured basket on a captured table
duration: 2.0
fps: 30
gravity: [0.0, 0.0, -9.81]
domain_lower: [-0.3, -0.3, -0.05]
domain_upper: [0.3, 0.3, 0.5]
ground_plane_z: 0.0
static:
  table:
    kind: gaussians
    path: synthetic:tabletop   # 0.6 x 0.6 x 0.04 m slab, its top at z = 0
    extraction_dx: 0.01
  basket:
    kind: gaussians
    path: synthetic:basket     # rim radius 0.14 m, 0.112 m tall, 17 mm walls
    extraction_dx: 0.006
    transform: {position: [0.0, 0.0, 0.012]}   # on the extracted table top (about +0.014 m)
bodies:
  apple:
    kind: rigid
    shape: sphere
    radius: 0.035
    density: 800.0
    transform: {position: [0.03, 0.02, 0.20]}
  orange:
    kind: rigid
    shape: sphere
    radius: 0.04
    density: 900.0
    transform: {position: [-0.05, 0.0, 0.27]}
  plum:
    kind: rigid
    shape: sphere
    radius: 0.022
    density: 1050.0
    transform: {position: [0.0, -0.06, 0.33]}
  lemon:
    kind: rigid
    shape: mesh
    path: assets/meshes/lemon.obj     # an ellipsoid 0.056 x 0.04 x 0.04 m
    density: 950.0
    transform: {position: [0.06, -0.02, 0.38], rotation_deg: [0.0, 20.0, 40.0]}
  pear:
    kind: rigid
    shape: mesh
    path: assets/meshes/pear.obj      # a tapered ellipsoid, 0.09 m tall
    density: 1000.0
    transform: {position: [-0.03, 0.06, 0.44], rotation_deg: [15.0, 0.0, 0.0]}
  apricot:
    kind: rigid
    shape: sphere
    radius: 0.025
    density: 1000.0
    transform: {position: [0.05, 0.06, 0.26]}
contact:
  restitution: 0.3
  friction: 0.6
  softness_dx: 0.25
