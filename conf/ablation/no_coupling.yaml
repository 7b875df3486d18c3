# The solvers share the space but do not interact: no MPM-SPH momentum exchange.
name: no_coupling
static_mesh: true
recoupling: true
coupling: false
