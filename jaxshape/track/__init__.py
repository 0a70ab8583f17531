"""Layer 2: learned shape dynamics and stochastic tracking (Heap 1998, §2.2.4, Chapter 5).

- particles: `Particles` (state vectors `(t_x, t_y, log s, θ, b)`, the previous state, the
  HPDM patch), `state_vector`, `pose_of`, `shapes_of`; `AbstractDynamics`, the propagation
  function's protocol.
- CONDENSATION: `Condensation` (factored sampling, propagation, constraint, fitness, an
  optional refiner; `init`, `step`, `run` over a sequence in one `lax.scan`), its
  `FrameEstimate` / `CondensationTrack`; log-space resampling (`multinomial`, `systematic`,
  `stratified`, `RESAMPLERS`), `normalise`, `effective_sample_size`.
- dynamics: `FokkerPlanck` (eq 2.13 as a learned or untrained second-order ARP),
  `MarkovDynamics` (patch-to-patch transitions, eqs 5.1-5.4, with soft membership, per-patch
  drift and Baum-Welch refinement from §5.6), `transition_matrix`, `cumulative_matrix`,
  `baum_welch`, `patch_emissions`, `conditional_samples` (Fig 5.4), `state_sequence`.
- hybrid tracker (§5.5): `ASMRefiner` (a fixed ASM budget per frame shared in proportion to
  fitness, `allocate`), `hybrid_tracker` (CONDENSATION with that refiner).
- scale: `run_sequences` (many sequences in one compiled call), `sweep` (settings x trials
  as one batched computation), `run_stream` (long sequences in chunks, bounded memory),
  `run_sharded` / `particle_mesh` / `shard_particles` (particles across devices),
  `initialize_distributed` / `process_share` / `sweep_across_processes` (across processes).
"""

from ._state import POSE_DIM as POSE_DIM
from ._state import AbstractDynamics as AbstractDynamics
from ._state import Particles as Particles
from ._state import particles as particles
from ._state import pose_of as pose_of
from ._state import shapes_of as shapes_of
from ._state import state_vector as state_vector

# --- dynamics (Fokker-Planck, Markov, Baum-Welch) ---
# isort: split
from ._fokker_planck import FokkerPlanck as FokkerPlanck
from ._hmm import baum_welch as baum_welch
from ._markov import MarkovDynamics as MarkovDynamics
from ._markov import conditional_samples as conditional_samples
from ._markov import cumulative_matrix as cumulative_matrix
from ._markov import patch_emissions as patch_emissions
from ._markov import transition_matrix as transition_matrix
from ._sequences import state_sequence as state_sequence

# --- CONDENSATION (resampling, tracker) ---
# isort: split
from ._condensation import Condensation as Condensation
from ._condensation import CondensationOptions as CondensationOptions
from ._condensation import CondensationTrack as CondensationTrack
from ._condensation import FrameEstimate as FrameEstimate
from ._resample import RESAMPLERS as RESAMPLERS
from ._resample import effective_sample_size as effective_sample_size
from ._resample import multinomial as multinomial
from ._resample import normalise as normalise
from ._resample import stratified as stratified
from ._resample import systematic as systematic

# --- hybrid tracker ---
# isort: split
from ._hybrid import ASMRefiner as ASMRefiner
from ._hybrid import allocate as allocate
from ._hybrid import hybrid_tracker as hybrid_tracker

# --- beyond one sequence, one device, one process ---
# isort: split
from ._batch import run_sequences as run_sequences
from ._batch import sweep as sweep
from ._distributed import initialize_distributed as initialize_distributed
from ._distributed import process_share as process_share
from ._distributed import sweep_across_processes as sweep_across_processes
from ._sharding import particle_mesh as particle_mesh
from ._sharding import run_sharded as run_sharded
from ._sharding import shard_particles as shard_particles
from ._stream import run_stream as run_stream
