"""The suite solves as the ``gbr`` command does: with MUMPS on the optimised BLAS where it can be built."""

import ocp

ocp.blas.activate()
