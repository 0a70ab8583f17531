"""Layer 4: files. Landmarks (`.pts`, IMM `.asf`), the IMM hand data set, model files.

`import jaxshape.io` needs only numpy; JAX and equinox load when a model is saved or loaded.
"""

from ._asf import AsfShape as AsfShape
from ._asf import read_asf as read_asf
from ._imm import ImmHands as ImmHands
from ._imm import default_data_dir as default_data_dir
from ._imm import load_imm_hands as load_imm_hands
from ._model_file import load as load
from ._model_file import register_model_type as register_model_type
from ._model_file import save as save
from ._pts import read_pts as read_pts
from ._pts import write_pts as write_pts
