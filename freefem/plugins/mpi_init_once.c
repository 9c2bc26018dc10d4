/* LD_PRELOAD shim for MPI runs. FreeFem++-mpi finalizes MPI on its way out even when the
   script failed, and then mpirun waits for the other ranks, which sit in a collective: the
   job hangs. Here MPI_Finalize does nothing, and the one real finalization runs at exit -
   after a normal end only: a rank that fails (non-zero status) leaves without finalizing,
   so that mpirun stops the whole job. MPI_Init initializes only if MPI is not yet (Debian's
   MUMPS_seq plugin, which the project no longer loads, called it a second time; FreeFem++-mpi
   itself uses MPI_Init_thread). */
#define _DEFAULT_SOURCE
#include <stdlib.h>
int PMPI_Init(int *argc, char ***argv);
int PMPI_Initialized(int *flag);
int PMPI_Finalized(int *flag);
int PMPI_Finalize(void);

static void finalize_once(int status, void *unused)
{
  int done = 0;
  (void)unused;
  if (status != 0) return;
  PMPI_Finalized(&done);
  if (!done) PMPI_Finalize();
}

static int registered = 0;
static void register_finalize(void)
{
  if (!registered) { on_exit(finalize_once, NULL); registered = 1; }
}

int MPI_Init(int *argc, char ***argv)
{
  int started = 0, rc = 0;
  PMPI_Initialized(&started);
  if (!started) rc = PMPI_Init(argc, argv);
  register_finalize();
  return rc;
}

int MPI_Finalize(void) { return 0; }

/* FreeFem++-mpi's own initialization registers the finalization too (not a constructor:
   the preloaded shim is also loaded into the shells that exec() starts, which have no MPI) */
int PMPI_Init_thread(int *argc, char ***argv, int required, int *provided);
int MPI_Init_thread(int *argc, char ***argv, int required, int *provided)
{
  int rc = PMPI_Init_thread(argc, argv, required, provided);
  register_finalize();
  return rc;
}
