"""Layer 2: fitting shape models to images (Heap 1998, §2.2.3, §3.5, §4.5, §6.3).

- `asm`: Active Shape Model search for any model through the shape-model protocol (eqs
  2.7-2.12; hybrid models through eq 3.10; HPDM constraints; weights and directional
  weights, eqs 6.15-6.18 in 2D), multi-resolution, in one compiled loop; ASM tracking over a
  frame sequence (`lax.scan`).
- Both measure the image through a `jaxshape.image.ContourMeasure` (profiles, edges,
  smoothing and fitness declared once).
- `refine`: gradient-based pose-and-shape refinement with optimistix, vmapped over starts.
"""

from ._asm import ASMOptions as ASMOptions
from ._asm import ASMResult as ASMResult
from ._asm import ASMState as ASMState
from ._asm import ASMTrack as ASMTrack
from ._asm import asm as asm
from ._asm import asm_iteration as asm_iteration
from ._asm import asm_search as asm_search
from ._asm import asm_start as asm_start
from ._asm import asm_step as asm_step
from ._asm import asm_track as asm_track
from ._refine import RefineResult as RefineResult
from ._refine import refine as refine
from ._refine import refine_many as refine_many
