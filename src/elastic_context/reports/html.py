"""reports/index.html: one self-contained page (images embedded) from the report's Markdown files.

markdown-it-py renders the Markdown (CommonMark with pipe tables); its image rule is replaced so
that every figure is embedded as a data: URI and the page needs no other file.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path

from markdown_it import MarkdownIt

from elastic_context.io import write_text_atomic

STYLE = """body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:.3em .6em}
td{text-align:right}td:first-child{text-align:left}img{max-width:100%}h1{border-top:2px solid #ddd;padding-top:.8em}
figure{margin:1.5em 0}figcaption{color:#555;font-size:.9em}"""


def embedded_image(path: Path, alt: str) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'


def renderer(base: Path) -> MarkdownIt:
    """A Markdown renderer whose images are files relative to `base`, embedded."""

    def render_image(self, tokens, idx, options, env) -> str:  # bound to markdown-it's renderer
        token = tokens[idx]
        source = base / str(token.attrGet("src"))
        if source.is_file():
            return embedded_image(source, token.content)
        return f"[missing figure: {html.escape(str(token.attrGet('src')))}]"

    markdown = MarkdownIt("commonmark", {"html": False}).enable("table")
    markdown.add_render_rule("image", render_image)
    return markdown


def markdown_to_html(text: str, base: Path) -> str:
    """HTML for the report's Markdown; image paths are relative to `base` and get embedded."""
    return renderer(base).render(text)


def inline(text: str) -> str:
    """One line of Markdown as inline HTML (no enclosing paragraph)."""
    return renderer(Path(".")).renderInline(text)


def write_index(destination: Path, title: str, intro: str, lead: Path, headline_figures: list[tuple[str, Path]],
                documents: list[Path], figures: list[tuple[str, Path]]) -> None:
    """One page: the title, the `lead` document (the results at a glance) and its headline figures,
    the intro, every Markdown document, then the extra captioned figures."""
    body = [f"<h1>{inline(title)}</h1>", markdown_to_html(lead.read_text(encoding="utf-8"), lead.parent)]
    body += [f"<figure>{embedded_image(path, caption)}<figcaption>{inline(caption)}</figcaption></figure>"
             for caption, path in headline_figures]
    body.append(f"<p>{inline(intro)}</p>")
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
