"""The report as one self-contained HTML file: Bokeh's JavaScript and CSS inlined
(``bokeh.resources.INLINE``), every figure of every section in one Bokeh document (so that
the time plots' shared x range links them across sections), no request to any server: the
file works offline and on its own, as ``aliv estimate --report``'s did.

The page is Bokeh's own file template (``bokeh.core.templates.FILE``) extended: a title, a
contents list, the summary table with the legend of the mode colours, then each section: its
heading, what it shows, its tables, its figures (``embed(roots[...])``: each section's figures
are one root, named ``section_<id>``), its notes; the whole JSON at the end.
"""

from __future__ import annotations

import html
import json
from dataclasses import dataclass

from jinja2 import Template

from flightdata.flight import JsonValue
from replay.flight_report.plots import Context, Section, mode_color
from replay.flight_report.summary import ROWS

STYLE = """
body{font-family:sans-serif;max-width:1400px;margin:1em auto;padding:0 1em;color:#222;
height:auto}
h1{font-size:1.5em}h2{margin-top:1.6em;border-bottom:1px solid #ccc}
table{border-collapse:collapse;margin:0.5em 0}th,td{border:1px solid #ccc;padding:2px 8px;
text-align:left;font-size:90%}ul.notes li{color:#805000}
.modes span{display:inline-block;padding:1px 8px;margin:2px;border-radius:3px;color:#fff}
nav a{margin-right:1em}pre{background:#f6f6f6;padding:0.5em;font-size:75%;overflow:auto;
max-height:30em}details{margin:0.5em 0}
"""

TEMPLATE = Template("""{% extends base %}
{% block postamble %}<style>{{ style }}</style>{% endblock %}
{% block contents %}
<h1>{{ title }}</h1>
<nav>{{ nav }}</nav>
{{ head }}
{% for s in sections %}
<section id="{{ s.id }}" class="report-section"><h2>{{ s.title }}</h2><p>{{ s.intro }}</p>
{{ s.html }}
{% if s.root %}<div class="plots" data-section="{{ s.id }}">
{{ embed(roots[s.root]) }}</div>{% endif %}
{{ s.notes }}
</section>
{% endfor %}
<h2 id="json">Figures as JSON</h2><pre>{{ json }}</pre>
{% endblock %}
""")


@dataclass(frozen=True)
class _Rendered:
    """A section as the template takes it: escaped text, its root's name, its notes."""

    id: str
    title: str
    intro: str
    html: str
    root: str | None
    notes: str


def _summary_table(summary: dict[str, JsonValue]) -> str:
    rows = []
    for key, label, unit in ROWS:
        value = summary.get(key)
        if value is None:
            continue
        text = f"{value:.4g}" if isinstance(value, float) else str(value)
        rows.append(f"<tr><th>{html.escape(label)}</th><td>{html.escape(text)}"
                    f"{(' ' + html.escape(unit)) if unit else ''}</td></tr>")
    return f"<table class=\"summary\">{''.join(rows)}</table>"


def _mode_legend(ctx: Context) -> str:
    seen: dict[str, str] = {}
    names = list(dict.fromkeys(run.mode for run in ctx.modes))
    if not names:
        return "<p>The log says nothing of flight modes: no shading.</p>"
    chips = "".join(f"<span style=\"background:{mode_color(m, seen)}\">{html.escape(m)}</span>"
                    for m in names)
    return (f"<p class=\"modes\">Flight modes (the shading of every time plot; paler while "
            f"disarmed): {chips}</p>")


def render(ctx: Context, title: str, summary: dict[str, JsonValue], sections: list[Section],
           data: dict[str, JsonValue]) -> str:
    """The page (module doc); ``data``: the JSON shown at its end."""
    from bokeh.embed import file_html
    from bokeh.layouts import column, row
    from bokeh.resources import INLINE

    roots = []
    rendered = []
    for s in sections:
        root = None
        if s.plots:
            root = f"section_{s.id}"
            layout = (row(s.plots, name=root) if s.side_by_side
                      else column(s.plots, sizing_mode="stretch_width", name=root))
            roots.append(layout)
        notes = "".join(f"<li>{html.escape(n)}</li>" for n in s.notes)
        rendered.append(_Rendered(s.id, html.escape(s.title), s.intro, s.html, root,
                                  f"<ul class=\"notes\">{notes}</ul>" if notes else ""))
    nav = "".join(f"<a href=\"#{s.id}\">{html.escape(s.title)}</a>" for s in sections)
    head = (f"<section id=\"summary\" class=\"report-section\"><h2>Flight summary</h2>"
            f"{_summary_table(summary)}{_mode_legend(ctx)}</section>")
    text = json.dumps(data, indent=1, allow_nan=False, default=str)
    return file_html(roots, resources=INLINE, title=title, template=TEMPLATE,
                     template_variables={"base": _base(), "style": STYLE,
                                         "title": html.escape(title), "nav": nav, "head": head,
                                         "sections": rendered, "json": html.escape(text)})


def _base() -> Template:
    from bokeh.core.templates import FILE

    return FILE
