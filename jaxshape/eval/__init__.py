"""Layer 3: model evaluation: accuracy, specificity, variance captured, tracking errors."""

from ._metrics import Accuracy as Accuracy
from ._metrics import Specificity as Specificity
from ._metrics import accuracy as accuracy
from ._metrics import deviation_spectrum as deviation_spectrum
from ._metrics import global_space as global_space
from ._metrics import maximally_non_valid as maximally_non_valid
from ._metrics import project_in_model_frame as project_in_model_frame
from ._metrics import same_frame as same_frame
from ._metrics import specificity as specificity
from ._metrics import variance_captured as variance_captured
from ._nearest import nearest_neighbours as nearest_neighbours
from ._select_k import PatchChoice as PatchChoice
from ._select_k import select_patches as select_patches
from ._tracking import contour_distance as contour_distance
from ._tracking import contour_errors as contour_errors
from ._tracking import point_to_polyline as point_to_polyline
from ._tracking import recovery_frames as recovery_frames
from ._tracking import tracked_fraction as tracked_fraction
from ._tracking import tracking_summary as tracking_summary
