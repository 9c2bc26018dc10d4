"""Tools of the project: the FreeFEM runner (ffrun) shared by the studies and the tests,
the benchmark yardsticks (bench/), the MPI launcher and the system set-up scripts."""
