"""A report as a list of blocks, written both as markdown and as HTML (the study and integration reports)."""

from __future__ import annotations

import html as html_lib
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["Document"]

_STYLE = (
    "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}td,th{border:1px solid #ccc;"
    "padding:2px 6px}table{border-collapse:collapse}img{max-width:100%}figcaption{font-style:italic}</style>"
)


@dataclass
class Document:
    """Headings, paragraphs, tables and figures (a PNG path relative to the report and its caption)."""

    title: str
    blocks: list[tuple[str, object]] = field(default_factory=list)

    def heading(self, text: str, level: int = 2) -> None:
        self.blocks.append(("heading", (level, text)))

    def text(self, paragraph: str) -> None:
        self.blocks.append(("text", paragraph))

    def table(self, rows: list[list[str]]) -> None:
        """``rows[0]`` is the header; the first column is left-aligned, the others right-aligned."""
        self.blocks.append(("table", rows))

    def figure(self, path: str, caption: str) -> None:
        self.blocks.append(("figure", (path, caption)))

    def write(self, out: Path, stem: str = "report") -> tuple[Path, Path]:
        """Write ``<stem>.md`` and ``<stem>.html`` into ``out``; returns both paths."""
        out.mkdir(parents=True, exist_ok=True)
        markdown, page = out / f"{stem}.md", out / f"{stem}.html"
        markdown.write_text(self.markdown(), encoding="utf-8")
        page.write_text(self.html(), encoding="utf-8")
        return markdown, page

    def markdown(self) -> str:
        lines = [f"# {self.title}", ""]
        for kind, value in self.blocks:
            if kind == "heading":
                level, text = value
                lines += ["#" * level + f" {text}", ""]
            elif kind == "text":
                lines += [str(value), ""]
            elif kind == "table":
                head, *body = value
                rule = ["---"] + ["---:"] * (len(head) - 1)
                lines += ["| " + " | ".join(map(str, row)) + " |" for row in [head, rule, *body]] + [""]
            else:
                path, caption = value
                lines += [f"![{caption}]({path})", "", f"*{caption}*", ""]
        return "\n".join(lines)

    def html(self) -> str:
        esc = html_lib.escape
        parts = [
            f"<!doctype html><meta charset='utf-8'><title>{esc(self.title)}</title>",
            _STYLE,
            f"<h1>{esc(self.title)}</h1>",
        ]
        for kind, value in self.blocks:
            if kind == "heading":
                level, text = value
                parts.append(f"<h{level}>{esc(text)}</h{level}>")
            elif kind == "text":
                parts.append(f"<p>{esc(str(value))}</p>")
            elif kind == "table":
                head, *body = value
                header = "".join(f"<th>{esc(str(c))}</th>" for c in head)
                rows = "".join("<tr>" + "".join(f"<td>{esc(str(c))}</td>" for c in r) + "</tr>" for r in body)
                parts.append(f"<table><tr>{header}</tr>{rows}</table>")
            else:
                path, caption = value
                parts.append(
                    f"<figure><img src='{esc(path)}' alt='{esc(caption)}'>"
                    f"<figcaption>{esc(caption)}</figcaption></figure>"
                )
        return "\n".join(parts) + "\n"
