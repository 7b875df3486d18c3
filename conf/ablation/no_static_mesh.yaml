# M_static is replaced by an ideal ground plane at scene.ground_plane_z (the "ideal plane"
# of prior work). Penetration is still measured against the scene's real M_static.
name: no_static_mesh
static_mesh: false
recoupling: true
