"""Time integration of the mechanics: the scheme contract, the implicit (Newton, PETSc SNES) and
explicit (central differences) schemes, the bordered Newton of the volume laws, the step-size control
and the PETSc options.

Imports only mechanics and the bottom modules."""
