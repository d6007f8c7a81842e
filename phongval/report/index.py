"""The index of a report folder: every material ranked, with thumbnails, sortable in the browser; one writer for
validate's folders and batch's."""

from __future__ import annotations

import base64
import html
import os

import numpy as np

from ..imageio import write_text

INDEX_COLUMNS = [("scene", "scene"), ("material", "material"), ("model", "model"),
                 ("chi2_noise", "noise-only red. chi2"), ("reduced_chi2", "red. chi2"), ("k_d", "K_D (g)"),
                 ("k_s", "K_S (g)"), ("n", "n"), ("flip", "FLIP"), ("anomalies", "check")]


_SORT_SCRIPT = """<script>
document.querySelectorAll('table.pv-index th').forEach(function(th,col){th.style.cursor='pointer';
 th.addEventListener('click',function(){var t=th.closest('table'),rows=Array.prototype.slice.call(t.rows,1);
  var dir=th.getAttribute('data-dir')==='asc'?-1:1;t.querySelectorAll('th').forEach(function(x){
   x.removeAttribute('data-dir');});th.setAttribute('data-dir',dir===1?'asc':'desc');
  rows.sort(function(a,b){var x=a.cells[col].getAttribute('data-v'),y=b.cells[col].getAttribute('data-v');
   var fx=parseFloat(x),fy=parseFloat(y);if(!isNaN(fx)&&!isNaN(fy))return dir*(fx-fy);
   return dir*String(x).localeCompare(String(y));});rows.forEach(function(r){t.tBodies[0].appendChild(r);});
  t.setAttribute('data-sorted',th.textContent+' '+th.getAttribute('data-dir'));});});
</script>"""


def _rank_value(e: dict) -> float:
    try:
        return float(e.get("chi2_noise", "nan"))
    except ValueError:
        return float("nan")


def write_index(folder: str, entries: list[dict]) -> tuple[str, str]:
    """index.html and index.md linking every material report, ranked by the noise-only reduced chi-square (how
    far beyond the noise Phong is), worst first, with anomalies marked; materials not fitted come last. The HTML
    table sorts by any column (click its header) and shows a thumbnail (reference | Phong) per material. Entries
    have scene, material, model, page, md, thumb (paths relative to folder) and the headline figures."""
    ranked = sorted(entries, key=lambda e: (not np.isfinite(_rank_value(e)), -np.nan_to_num(_rank_value(e))))
    h = ["<!doctype html><html><head><meta charset='utf-8'><title>phongval reports</title><style>body{font-family:"
         "sans-serif;max-width:1200px;margin:1em auto}td,th{border:1px solid #ccc;padding:2px 6px;font-size:13px}"
         "table{border-collapse:collapse}td.pv-bad{color:#a00}th[data-dir=asc]:after{content:' \\25B2'}"
         "th[data-dir=desc]:after{content:' \\25BC'}</style></head><body><h1>phongval reports</h1>"
         "<p>Ranked by the noise-only reduced chi-square (1 is the reference noise alone; larger is further beyond "
         "it), worst first. Click a column header to sort by it. The thumbnail shows the reference and the Phong fit "
         "side by side.</p><table class='pv-index'><thead><tr><th>thumbnail</th>"
         + "".join(f"<th>{html.escape(label)}</th>" for _, label in INDEX_COLUMNS) + "</tr></thead><tbody>"]
    for e in ranked:
        thumb = ""
        if e.get("thumb") and os.path.isfile(os.path.join(folder, e["thumb"])):
            with open(os.path.join(folder, e["thumb"]), "rb") as fh:
                thumb = (f"<img alt='{html.escape(e['material'])}' src='data:image/png;base64,"
                         f"{base64.b64encode(fh.read()).decode()}'>")
        cells = [f"<td data-v=''>{thumb}</td>"]
        for key, _ in INDEX_COLUMNS:
            v = str(e.get(key, "-"))
            shown = html.escape(v)
            if key == "material" and e.get("page"):
                shown = f"<a href='{html.escape(e['page'])}'>{html.escape(e['material'])}</a>"
            bad = " class='pv-bad'" if key == "anomalies" and v not in ("", "-") else ""
            cells.append(f"<td data-v='{html.escape(v)}'{bad}>{shown}</td>")
        h.append("<tr>" + "".join(cells) + "</tr>")
    h.append("</tbody></table>" + _SORT_SCRIPT + "</body></html>")
    m = ["# phongval reports", "", "Ranked by the noise-only reduced chi-square, worst first.", "",
         "| " + " | ".join(label for _, label in INDEX_COLUMNS) + " |", "|" + "---|" * len(INDEX_COLUMNS)]
    for e in ranked:
        cells = [str(e.get(key, "-")).replace("|", "\\|") for key, _ in INDEX_COLUMNS]
        if e.get("md"):
            cells[1] = f"[{e['material']}]({e['md']})"
        m.append("| " + " | ".join(cells) + " |")
    paths = (os.path.join(folder, "index.html"), os.path.join(folder, "index.md"))
    for p, text in zip(paths, ("\n".join(h), "\n".join(m) + "\n")):
        write_text(p, text)
    return paths
