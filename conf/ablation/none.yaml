# The full framework.
name: none
static_mesh: true
recoupling: true
