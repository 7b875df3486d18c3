# Only the simulation particles are shown and exported, as small isotropic splats; the
# asset's Gaussians are not updated.
name: no_recoupling
static_mesh: true
recoupling: false
