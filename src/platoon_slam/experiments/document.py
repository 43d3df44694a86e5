"""A report as a list of blocks, written both as Markdown (figures beside it) and as one
self-contained HTML file (figures embedded), so the two never say different things."""

from __future__ import annotations

import base64
import html
from dataclasses import dataclass, field
from pathlib import Path
from typing import Union

from ..formats import atomic


@dataclass
class Heading:
    text: str
    level: int = 2


@dataclass
class Paragraph:
    text: str  # plain text; `code` spans are kept


@dataclass
class Table:
    header: list[str]
    rows: list[list[str]]
    caption: str = ""


@dataclass
class Figure:
    path: Path  # a PNG beside the report (an SVG of the same name may sit next to it)
    caption: str


@dataclass
class Code:
    text: str
    language: str = ""


Block = Union[Heading, Paragraph, Table, Figure, Code]


@dataclass
class Document:
    title: str
    blocks: list[Block] = field(default_factory=list)

    def add(self, *blocks: Block) -> "Document":
        self.blocks.extend(blocks)
        return self

    def markdown(self, folder: Path) -> str:
        out = [f"# {self.title}", ""]
        for b in self.blocks:
            if isinstance(b, Heading):
                out += ["#" * b.level + " " + b.text, ""]
            elif isinstance(b, Paragraph):
                out += [b.text, ""]
            elif isinstance(b, Table):
                if b.caption:
                    out += [b.caption, ""]
                out += ["| " + " | ".join(b.header) + " |", "|" + "---|" * len(b.header)]
                out += ["| " + " | ".join(cell.replace("|", "\\|") for cell in row) + " |" for row in b.rows] + [""]
            elif isinstance(b, Figure):
                rel = Path(b.path).relative_to(folder).as_posix()
                out += [f"![{b.caption}]({rel})", "", f"*{b.caption}*", ""]
            elif isinstance(b, Code):
                out += [f"```{b.language}", b.text.rstrip("\n"), "```", ""]
        return "\n".join(out)

    def html(self) -> str:
        body = [f"<h1>{html.escape(self.title)}</h1>"]
        for b in self.blocks:
            if isinstance(b, Heading):
                body.append(f"<h{b.level}>{html.escape(b.text)}</h{b.level}>")
            elif isinstance(b, Paragraph):
                body.append(f"<p>{_inline(b.text)}</p>")
            elif isinstance(b, Table):
                caption = f"<caption>{_inline(b.caption)}</caption>" if b.caption else ""
                head = "".join(f"<th>{_inline(h)}</th>" for h in b.header)
                rows = "".join("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in row) + "</tr>" for row in b.rows)
                body.append(f"<table>{caption}<thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
            elif isinstance(b, Figure):
                data = base64.b64encode(Path(b.path).read_bytes()).decode("ascii")
                body.append(
                    f'<figure><img alt="{html.escape(b.caption)}" src="data:image/png;base64,{data}">'
                    f"<figcaption>{_inline(b.caption)}</figcaption></figure>"
                )
            elif isinstance(b, Code):
                body.append(f"<pre><code>{html.escape(b.text)}</code></pre>")
        return (
            f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>{html.escape(self.title)}</title>'
            f"<style>{STYLE}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n"
        )

    def write(self, folder: Path, stem: str = "report") -> tuple[Path, Path]:
        folder = Path(folder)
        md, page = folder / f"{stem}.md", folder / f"{stem}.html"
        atomic.write_text(md, self.markdown(folder))
        atomic.write_text(page, self.html())
        return md, page


def _inline(text: str) -> str:
    """Escape, then turn `code` spans into <code>."""
    parts = html.escape(text).split("`")
    return "".join(f"<code>{p}</code>" if i % 2 else p for i, p in enumerate(parts))


STYLE = """
body { font: 15px/1.5 system-ui, sans-serif; max-width: 1100px; margin: 2em auto; padding: 0 1em; color: #222; }
table { border-collapse: collapse; margin: 1em 0; font-size: 13px; }
th, td { border: 1px solid #ccc; padding: 3px 8px; text-align: right; }
th:first-child, td:first-child { text-align: left; }
caption { caption-side: top; text-align: left; padding-bottom: 4px; color: #444; }
figure { margin: 1.5em 0; } img { max-width: 100%; } figcaption { color: #444; font-size: 13px; }
pre { background: #f5f5f5; padding: 0.8em; overflow-x: auto; font-size: 12px; }
code { background: #f2f2f2; padding: 0 3px; }
"""
