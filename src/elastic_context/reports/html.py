"""reports/index.html: one self-contained page (images embedded) from the report's Markdown files.

The Markdown is the small subset the report writes: headings, paragraphs, lists, pipe tables,
images, `code` and *emphasis*; anything else is shown as text.
"""

from __future__ import annotations

import base64
import html
import re
from pathlib import Path

from elastic_context.io import write_text_atomic

_IMAGE = re.compile(r"^!\[(?P<alt>[^\]]*)\]\((?P<src>[^)]+)\)$")
STYLE = """body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:.3em .6em}
td{text-align:right}td:first-child{text-align:left}img{max-width:100%}h1{border-top:2px solid #ddd;padding-top:.8em}
figure{margin:1.5em 0}figcaption{color:#555;font-size:.9em}"""


def embedded_image(path: Path, alt: str) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'


def inline(text: str) -> str:
    text = html.escape(text)
    text = re.sub(r"`([^`]+)`", r"<code>\1</code>", text)
    return re.sub(r"(?<![\w*])\*([^*]+)\*(?![\w*])", r"<em>\1</em>", text)


def _table(rows: list[str]) -> str:
    cells = [[c.strip() for c in row.strip().strip("|").split("|")] for row in rows]
    header, body = cells[0], [r for r in cells[2:]]
    out = ["<table><thead><tr>", *(f"<th>{inline(c)}</th>" for c in header), "</tr></thead><tbody>"]
    for row in body:
        out += ["<tr>", *(f"<td>{inline(c)}</td>" for c in row), "</tr>"]
    return "".join(out + ["</tbody></table>"])


def markdown_to_html(text: str, base: Path) -> str:
    """HTML for the report's Markdown; image paths are relative to `base` and get embedded."""
    blocks, paragraph, listing, table = [], [], [], []

    def flush():
        if paragraph:
            blocks.append(f"<p>{inline(' '.join(paragraph))}</p>")
        if listing:
            blocks.append("<ul>" + "".join(f"<li>{inline(item)}</li>" for item in listing) + "</ul>")
        if table:
            blocks.append(_table(table))
        paragraph.clear(), listing.clear(), table.clear()

    for line in text.splitlines():
        stripped = line.strip()
        image = _IMAGE.match(stripped)
        if stripped.startswith("|"):
            if paragraph or listing:
                flush()
            table.append(stripped)
            continue
        if table:
            flush()
        if not stripped:
            flush()
        elif stripped.startswith("#"):
            flush()
            level = len(stripped) - len(stripped.lstrip("#"))
            blocks.append(f"<h{level}>{inline(stripped[level:].strip())}</h{level}>")
        elif image:
            flush()
            source = base / image["src"]
            blocks.append(embedded_image(source, image["alt"]) if source.is_file()
                          else f"<p>[missing figure: {html.escape(image['src'])}]</p>")
        elif stripped.startswith("- "):
            if paragraph:
                flush()
            listing.append(stripped[2:])
        else:
            if listing:
                flush()
            paragraph.append(stripped)
    flush()
    return "\n".join(blocks)


def write_index(destination: Path, title: str, intro: str, documents: list[Path],
                figures: list[tuple[str, Path]]) -> None:
    """One page: the intro, every Markdown document, then the extra captioned figures."""
    body = [f"<h1>{inline(title)}</h1>", f"<p>{inline(intro)}</p>"]
    for document in documents:
        body.append(markdown_to_html(document.read_text(encoding="utf-8"), document.parent))
    if figures:
        body.append("<h1>Figures</h1>")
    for caption, path in figures:
        body.append(f"<figure>{embedded_image(path, caption)}<figcaption>{inline(caption)}</figcaption></figure>")
    page = ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(title)}</title><style>{STYLE}</style></head><body>\n"
            + "\n".join(body) + "\n</body></html>\n")
    write_text_atomic(destination, page)
