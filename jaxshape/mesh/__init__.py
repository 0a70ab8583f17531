"""Layer 2: 3D deformable models (Heap 1998, Chapter 6): 2-simplex meshes, physically based
fitting to volumes, 3D PDM tracking from one or two 2D views, self-occlusion, stereo."""

from ._topology import SimplexTopology as SimplexTopology
from ._topology import check_topology as check_topology
from ._topology import dual_mesh as dual_mesh
from ._topology import geodesic_sphere as geodesic_sphere
from ._topology import mesh_edges as mesh_edges
from ._topology import simplex_sphere as simplex_sphere
from ._topology import vertex_normals as vertex_normals
