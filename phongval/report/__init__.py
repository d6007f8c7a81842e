"""Reports: per material a self-contained HTML page (images embedded) and a Markdown page with PNG figures, an index
page, and the fitted materials as Wavefront MTL.

- `page`: a material's pages; `tables`: their tables; `verdict`: their opening sentences and anomalies;
- `index`: the ranked index of a folder (validate's and batch's); `mtl`: Wavefront MTL;
- `viewer`: the interactive reference / Phong / residual comparison (RGBE images decoded in the page).

The figures are phongval.plots'. The names below are the public report API.
"""

from ..plots.figure import MAX_FIGURE_WIDTH
from .index import write_index
from .mtl import write_mtl
from .page import SPP_CAPTION, thumbnail_png, write_material_report
from .tables import transport_fit_table
from .verdict import NOISE_VERDICT, anomalies, split_sentence, verdict

__all__ = ["write_material_report", "write_index", "write_mtl", "verdict", "anomalies", "thumbnail_png",
           "split_sentence", "transport_fit_table", "MAX_FIGURE_WIDTH", "NOISE_VERDICT", "SPP_CAPTION"]
