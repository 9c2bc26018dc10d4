#!/usr/bin/env bash
# tools/ff-mpirun.sh NP SCENE [ARGS...]: run a scene on NP MPI ranks (FreeFem++-mpi) with
# -DwithMPI=1. Each rank holds the whole mesh and state, assembles the volume terms over its
# METIS part of the mesh (grown by a few element layers, freefem/mesh.idp) and factorizes and
# solves the Schwarz subdomains inside it (freefem/solvers/schwarz.idp); vectors are summed over the
# ranks' owned rows. Rank 0 writes the outputs and the terminal log, the other ranks their
# logs under OUT/ranks/.
# Environment: MPIRUN_ARGS (e.g. "--hostfile hosts"), FREEFEM_MPI (FreeFem++-mpi),
# FFFLAGS (-nw -ns -v 0), MPI_SHIM (the library that finalizes MPI only after a normal end,
# so that a failing rank stops the job; built by make as build/plugins/mpi_init_once.so).
set -euo pipefail
if [ $# -lt 2 ]; then echo "usage: $0 NP SCENE [ARGS...]" >&2; exit 2; fi
np=$1; scene=$2; shift 2
case "$np" in ''|*[!0-9]*|0) echo "error: NP must be a positive integer, got '$np'" >&2; exit 2;; esac
here=$(cd "$(dirname "$0")/.." && pwd)
shim=${MPI_SHIM:-$here/build/plugins/mpi_init_once.so}
[ -f "$shim" ] || { echo "error: $shim is missing (make $shim)" >&2; exit 2; }
[ -f "$scene" ] || { echo "error: scene $scene does not exist" >&2; exit 2; }
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
# plugins built for MPI first (Debian's mpi/ folder), then the serial ones
export FF_LOADPATH="$here/build/plugins;/usr/lib/freefem++/mpi;/usr/lib/freefem++"
export FF_INCLUDEPATH=${FF_INCLUDEPATH:-/usr/include/freefem++/idp}
# shellcheck disable=SC2086
exec mpirun -np "$np" --oversubscribe ${MPIRUN_ARGS:-} -x LD_PRELOAD="$shim" -x FF_LOADPATH -x FF_INCLUDEPATH \
  -x LD_LIBRARY_PATH -x OPENBLAS_NUM_THREADS \
  bash -c '[ "${OMPI_COMM_WORLD_RANK:-0}" = 0 ] || exec >/dev/null; exec "$@"' ff-rank \
  "${FREEFEM_MPI:-FreeFem++-mpi}" ${FFFLAGS:--nw -ns -v 0} "$scene" -DwithMPI=1 "$@"
