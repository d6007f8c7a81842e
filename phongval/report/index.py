"""The index of a report folder: every material ranked, with thumbnails, sortable in the browser; one writer for
validate's folders and batch's."""

from __future__ import annotations

import html
import os
from dataclasses import dataclass
from urllib.parse import quote

import numpy as np

from ..imageio import write_text

INDEX_COLUMNS = [("scene", "scene"), ("material", "material"), ("verdict", "who departs"), ("model", "model"),
                 ("departure", "sigma_model / signal [68%]"), ("chi2_noise", "noise-only red. chi2"),
                 ("k_d", "K_D (g)"), ("k_s", "K_S (g)"), ("n", "n"), ("flip", "FLIP"), ("anomalies", "check")]
# the ranking: sigma_model / signal, Phong's own misfit as a fraction of the material's signal (the model error the
# likelihood adds to the noise). It estimates a property of Phong and the scene, not of the samples: the noise-only
# chi-square grows with spp for the same misfit, so it ranks a 2048-spp material above a worse 64-spp one
RANK_KEY = "departure_value"


_SORT_SCRIPT = """<script>
document.querySelectorAll('table.pv-index th').forEach(function(th,col){th.style.cursor='pointer';
 th.addEventListener('click',function(){var t=th.closest('table'),rows=Array.prototype.slice.call(t.rows,1);
  var dir=th.getAttribute('data-dir')==='asc'?-1:1;t.querySelectorAll('th').forEach(function(x){
   x.removeAttribute('data-dir');});th.setAttribute('data-dir',dir===1?'asc':'desc');
  rows.sort(function(a,b){var x=a.cells[col].getAttribute('data-v'),y=b.cells[col].getAttribute('data-v');
   var ex=(x===null||x===''||x==='-'),ey=(y===null||y===''||y==='-');if(ex||ey)return ex===ey?0:(ex?1:-1);
   var fx=parseFloat(x),fy=parseFloat(y);if(!isNaN(fx)&&!isNaN(fy))return dir*(fx-fy);
   return dir*String(x).localeCompare(String(y));});rows.forEach(function(r){t.tBodies[0].appendChild(r);});
  t.setAttribute('data-sorted',th.textContent+' '+th.getAttribute('data-dir'));});});
</script>"""


def _rank_value(e: dict) -> float:
    try:
        return float(e.get(RANK_KEY, "nan"))
    except (TypeError, ValueError):
        return float("nan")


@dataclass(frozen=True)
class IndexRow:
    """One row of an index table: cells (as shown, one per column); values, what each cell sorts by (the cells
    when None); link, (column, HTML page, Markdown page) to link that column's cell to; thumb, an <img> shown in a
    first column of the HTML table; flagged, the columns marked as needing a reader's attention."""
    cells: tuple[str, ...]
    values: tuple[str, ...] | None = None
    link: tuple[int, str, str | None] | None = None
    thumb: str | None = None
    flagged: tuple[int, ...] = ()


def _linked_png(src: str, alt: str, style: str = "") -> str:
    """An <img> of the PNG at `src`, a path relative to the page (each image stored once, beside the page)."""
    return f"<img alt='{html.escape(alt)}'{style} src='{html.escape(quote(src))}'>"


def write_index_pages(folder: str, title: str, intro: tuple[str, str], header: list[str], rows: list[IndexRow],
                      figures: list[tuple[str, str, bytes]] = (), width: int = 1400) -> tuple[str, str]:
    """index.html and index.md of `folder`: the heading `title`, the intro ((HTML-escaped text, Markdown text)),
    the figures ((caption, file name beside index.md, PNG bytes or None); linked, as in the Markdown), and one
    table whose HTML form sorts by any column when its header is clicked (the first column holds the thumbnails
    when any row has one). The one index writer of phongval: validate's report folders and batch runs write theirs
    through it."""
    thumbs = any(r.thumb is not None for r in rows)
    h = [f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title.split(':')[0])}</title><style>"
         f"body{{font-family:sans-serif;max-width:{width}px;margin:1em auto}}td,th{{border:1px solid #ccc;padding:2px "
         "6px;font-size:13px}table{border-collapse:collapse;width:100%}td.pv-bad{color:#a00}"
         "th[data-dir=asc]:after{content:' "
         "\\25B2'}th[data-dir=desc]:after{content:' \\25BC'}</style></head><body>"
         f"<h1>{html.escape(title)}</h1><p>{intro[0]}</p>"]
    m = [f"# {title}", "", intro[1], ""]
    for cap, name, png in figures:
        h.append(f"<h2>{html.escape(cap)}</h2>" + _linked_png(name, cap, " style='max-width:100%'"))
        m += [f"## {cap}", "", f"![{cap}]({name})", ""]
    h.append("<table class='pv-index'><thead><tr>" + ("<th>reference | Phong</th>" if thumbs else "")
             + "".join(f"<th>{html.escape(c)}</th>" for c in header) + "</tr></thead><tbody>")
    m += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        values = r.values if r.values is not None else r.cells
        cells = [f"<td data-v=''>{r.thumb or ''}</td>"] if thumbs else []
        md = [c.replace("|", "\\|") for c in r.cells]
        for j, (c, v) in enumerate(zip(r.cells, values)):
            shown = html.escape(c).replace("_", "_<wbr>")  # long scene and material names may wrap there
            if r.link is not None and r.link[0] == j and r.link[1]:
                shown = f"<a href='{html.escape(r.link[1])}'>{shown}</a>"
                if r.link[2]:
                    md[j] = f"[{md[j]}]({r.link[2]})"
            bad = " class='pv-bad'" if j in r.flagged else ""
            cells.append(f"<td data-v='{html.escape(v)}'{bad}>{shown}</td>")
        h.append("<tr>" + "".join(cells) + "</tr>")
        m.append("| " + " | ".join(md) + " |")
    h.append("</tbody></table>" + _SORT_SCRIPT + "</body></html>")
    paths = (os.path.join(folder, "index.html"), os.path.join(folder, "index.md"))
    for p, text in zip(paths, ("\n".join(h), "\n".join(m) + "\n")):
        write_text(p, text)
    return paths


DUPLICATE_KEYS = ("model", "k_d", "k_s", "n", "chi2_noise", "flip", "departure")  # the figures, not the names


def _mark_duplicates(entries: list[dict]) -> list[dict]:
    """Entries whose fit equals an earlier one's in every figure the index shows (two scene files that render the
    same image: independent measurements never agree to four digits in all of them) get "same measurement as
    <scene>/<material>" in their check column."""
    seen, out = {}, []
    for e in entries:
        key = tuple(str(e.get(k)) for k in DUPLICATE_KEYS)
        if e.get("departure_value") is not None and key in seen:
            note = f"same measurement as {seen[key]}"
            e = {**e, "anomalies": note if e.get("anomalies") in (None, "", "-") else f"{e['anomalies']}; {note}"}
        else:
            seen.setdefault(key, f"{e.get('scene')}/{e.get('material')}")
        out.append(e)
    return out


def write_index(folder: str, entries: list[dict], title: str = "phongval reports", scene_image: str | None = None,
                up: str | None = None) -> tuple[str, str]:
    """index.html and index.md linking every material report, ranked by sigma_model / signal (RANK_KEY), worst
    first, with the culprit and anomalies marked; materials not fitted come last. The HTML
    table sorts by any column (click its header) and shows a thumbnail (reference | Phong) per material. Entries
    have scene, material, model, page, md, thumb (paths relative to folder) and the headline figures."""
    ranked = sorted(entries, key=lambda e: (not np.isfinite(_rank_value(e)), -np.nan_to_num(_rank_value(e))))
    ranked = _mark_duplicates(ranked)
    keys = [k for k, _ in INDEX_COLUMNS]
    rows = []
    for e in ranked:
        thumb = ""
        if e.get("thumb") and os.path.isfile(os.path.join(folder, e["thumb"])):
            thumb = _linked_png(e["thumb"], e["material"])
        cells = tuple(str(e.get(k, "-")) for k in keys)
        rank = _rank_value(e)
        values = tuple(f"{rank:.6g}" if k == "departure" and np.isfinite(rank) else c for k, c in zip(keys, cells))
        bad = tuple(j for j, k in enumerate(keys) if k == "anomalies" and cells[j] not in ("", "-"))
        rows.append(IndexRow(cells=cells, values=values, link=(keys.index("material"), e.get("page"), e.get("md")),
                             thumb=thumb, flagged=bad))
    intro = ("Ranked by sigma_model / signal, worst first: the model error Phong needs beside the reference noise, "
             "as a fraction of the material's RMS signal (with its 68% interval). Unlike a chi-square it does not "
             "grow with the samples. 'who departs' names the culprit (the material, the caster's light transport, "
             "both, or none beyond the noise; each page says why). Click a column header to sort by it; empty cells "
             "stay last. The thumbnail shows the reference (left) and the Phong fit (right).")
    h_intro, m_intro = html.escape(intro), intro
    if up:  # a scene's index within validate_many's reports: the link up first
        h_intro = f"<a href='{html.escape(quote(up))}'>all reports</a></p><p>" + h_intro
        m_intro = f"[all reports]({up.replace('.html', '.md')})\n\n" + m_intro
    figures = [("The scene (the reference, Mitsuba)", scene_image, None)] if scene_image else []
    return write_index_pages(folder, title, (h_intro, m_intro), [c for _, c in INDEX_COLUMNS], rows, figures)
