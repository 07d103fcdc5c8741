"""Sphinx extension: the figure gallery as cards, each with its notebook's main figure.

The directive ``gallery-cards`` takes a glob of documents relative to the page
(``notebooks/*``) and writes one card per document: a thumbnail of the document's
main figure, linked to it, and its title. A notebook's main figure is the first
image its cells output, or the first image of a cell tagged ``gallery-thumbnail``.

The thumbnails come from the notebooks as this build executed them, so they never go
stale and need no network. To have those images when the gallery page is read, the
extension reads every page with the directive after all other pages
(``env-before-read-docs``); while the notebooks are read it notes the file of each
main figure (``doctree-read``); the directive then writes a small copy of it under
``_build/gallery_thumbnails/`` (Pillow, which Matplotlib installs) and refers to it as
an ordinary image, which Sphinx copies into the site.
"""

from __future__ import annotations

from pathlib import Path

from docutils import nodes
from PIL import Image
from sphinx.addnodes import pending_xref
from sphinx.util.docutils import SphinxDirective
from sphinx.util.matching import patfilter

DIRECTIVE = "gallery-cards"
TAG = "gallery-thumbnail"
#: Largest thumbnail size [pixels]: width, height.
SIZE = (480, 300)
THUMBS = Path("_build") / "gallery_thumbnails"

CSS = """<style>
.pmctl-gallery {display: grid; grid-template-columns: repeat(auto-fill, minmax(15rem, 1fr));
  gap: 1rem; margin: 1rem 0 2rem;}
.pmctl-gallery-card {border: 1px solid var(--color-background-border, #ddd);
  border-radius: 6px; padding: 0.5rem; background: var(--color-background-secondary, #fafafa);}
.pmctl-gallery-card img {width: 100%; height: 10rem; object-fit: contain; background: white;}
.pmctl-gallery-card p {margin: 0.4rem 0 0; font-size: 0.9em; line-height: 1.3;}
</style>"""


def _tagged(node):
    while node is not None:
        if TAG in (node.get("cell_metadata") or {}).get("tags", []):
            return True
        node = node.parent
    return False


def _note_main_figure(app, doctree):
    env = app.env
    images = [n for n in doctree.findall(nodes.image) if not str(n["uri"]).startswith("http")]
    if not images:
        return
    main = next((n for n in images if _tagged(n)), images[0])
    # Sphinx's image collector (also on doctree-read) may have made the URI relative to
    # the source folder already, with the file it found in "candidates"
    found = main.get("candidates", {}).get("*")
    path = (Path(env.srcdir) / found if found
            else Path(env.relfn2path(main["uri"], env.docname)[1]))
    env.pmctl_gallery_figures[env.docname] = str(path)


class GalleryCards(SphinxDirective):
    """``gallery-cards PATTERN``: a card with thumbnail and title per matching document."""

    required_arguments = 1

    def run(self):
        """The cards, in a grid, with the style that lays them out."""
        env = self.env
        base = str(Path(env.docname).parent)
        pattern = self.arguments[0] if base == "." else f"{base}/{self.arguments[0]}"
        grid = nodes.container(classes=["pmctl-gallery"])
        for docname in sorted(patfilter(env.found_docs, pattern)):
            title = env.titles[docname].astext() if docname in env.titles else docname
            card = nodes.container(classes=["pmctl-gallery-card"])
            figure = env.pmctl_gallery_figures.get(docname)
            if figure is not None and Path(figure).is_file():
                target = Path(env.srcdir) / THUMBS / f"{docname.replace('/', '-')}.png"
                target.parent.mkdir(parents=True, exist_ok=True)
                with Image.open(figure) as image:
                    image.thumbnail(SIZE)
                    image.save(target)
                # the URI of a link to a document is known once pages are resolved
                link = nodes.reference("", "", internal=True, refuri="", pmctl_doc=docname)
                link += nodes.image(uri=f"/{THUMBS.as_posix()}/{target.name}",
                                    alt=f"main figure of: {title}")
                card += link
            xref = pending_xref("", refdomain="std", reftype="doc", reftarget=f"/{docname}",
                                refexplicit=True, refdoc=env.docname)
            xref += nodes.inline(title, title)
            card += nodes.paragraph("", "", xref)
            grid += card
        return [nodes.raw("", CSS, format="html"), grid]


def _read_gallery_last(app, env, docnames):
    def has_cards(docname):
        path = Path(env.doc2path(docname))
        return path.is_file() and "{" + DIRECTIVE + "}" in path.read_text(encoding="utf-8")

    last = [d for d in docnames if has_cards(d)]
    for docname in last:
        docnames.remove(docname)
    docnames.extend(last)


def _outdated(app, env, added, changed, removed):
    if not (added or changed or removed):
        return []
    return [d for d in env.found_docs if d in env.pmctl_gallery_pages]


def _record_page(app, doctree):
    if any(isinstance(n, nodes.container) and "pmctl-gallery" in n["classes"]
           for n in doctree.findall(nodes.container)):
        app.env.pmctl_gallery_pages.add(app.env.docname)


def _resolve_links(app, doctree, docname):
    for link in doctree.findall(nodes.reference):
        if "pmctl_doc" in link:
            link["refuri"] = app.builder.get_relative_uri(docname, link["pmctl_doc"])


def _init_env(app):
    if not hasattr(app.env, "pmctl_gallery_figures"):     # else kept from the last build
        app.env.pmctl_gallery_figures = {}
        app.env.pmctl_gallery_pages = set()


def _purge(app, env, docname):
    env.pmctl_gallery_figures.pop(docname, None)
    env.pmctl_gallery_pages.discard(docname)


def setup(app):
    """Register the directive and its event handlers.

    Parameters
    ----------
    app : sphinx.application.Sphinx
        The Sphinx application.

    Returns
    -------
    dict
        Extension metadata.
    """
    app.add_directive(DIRECTIVE, GalleryCards)
    app.connect("builder-inited", _init_env)
    app.connect("env-before-read-docs", _read_gallery_last)
    app.connect("env-get-outdated", _outdated)
    app.connect("env-purge-doc", _purge)
    app.connect("doctree-read", _note_main_figure)
    app.connect("doctree-read", _record_page)
    app.connect("doctree-resolved", _resolve_links)
    return {"parallel_read_safe": False, "parallel_write_safe": True}
