"""Layer 3: synthetic data sets with ground truth (Heap 1998, §3.4.1, §3.4.2, §4.4.1, §4.4.2)."""

from ._lamp10 import LAMP10_EDGES as LAMP10_EDGES
from ._lamp10 import LAMP10_MAPPING as LAMP10_MAPPING
from ._lamp10 import LAMP10_RIGID_PAIRS as LAMP10_RIGID_PAIRS
from ._lamp10 import Lamp10Set as Lamp10Set
from ._lamp10 import lamp10 as lamp10
from ._lamp10 import lamp10_from_angles as lamp10_from_angles
from ._lamp49 import LAMP49_ANGLE_RANGES as LAMP49_ANGLE_RANGES
from ._lamp49 import LAMP49_PARTS as LAMP49_PARTS
from ._lamp49 import LAMP49_PIVOTS as LAMP49_PIVOTS
from ._lamp49 import LampSet as LampSet
from ._lamp49 import lamp49 as lamp49
from ._lamp49 import lamp49_from_angles as lamp49_from_angles
from ._lamp49 import lamp49_pivots as lamp49_pivots
from ._lamp49 import sample_valid_lamp49 as sample_valid_lamp49
from ._pivoting_arm import PivotingArmSet as PivotingArmSet
from ._pivoting_arm import pivoting_arm as pivoting_arm
from ._point_sets import PointSet as PointSet
from ._point_sets import thick_circle as thick_circle
from ._point_sets import thick_circle_distance as thick_circle_distance
from ._point_sets import thick_u as thick_u
from ._point_sets import thick_u_distance as thick_u_distance
