/* LD_PRELOAD shim for MPI runs: Debian's MUMPS_seq plugin calls MPI_Init when FreeFEM loads
   it and MPI_Finalize when it closes, but FreeFem++-mpi has initialized MPI already (with
   MPI_Init_thread, which this shim leaves alone). MPI_Init initializes only if MPI is not
   yet, MPI_Finalize does nothing, and the one real finalization runs at exit - after a
   normal end only: a rank that fails (non-zero status) leaves without finalizing, so that
   mpirun stops the whole job instead of leaving the other ranks waiting in a collective. */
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

int MPI_Init(int *argc, char ***argv)
{
  int started = 0, rc = 0;
  PMPI_Initialized(&started);
  if (!started) rc = PMPI_Init(argc, argv);
  if (!registered) { on_exit(finalize_once, NULL); registered = 1; }
  return rc;
}

int MPI_Finalize(void) { return 0; }
