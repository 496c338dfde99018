"""Check that a built HTML site needs no network: every script and stylesheet is local.

Run by ``make docs`` after the build::

    python docs/check_offline.py docs/_build/html

Exits 1, naming the page and the address, when a page loads a script or a
stylesheet from another host, or when the MathJax the pages load is missing.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

_LOADS = re.compile(r"""<(?:script|link)\b[^>]*?\b(?:src|href)\s*=\s*["']([^"']+)["']""", re.I)


def problems(site: Path) -> list[str]:
    """What in ``site`` would need the network, or is missing (one line each)."""
    found = []
    pages = sorted(site.rglob("*.html"))
    if not pages:
        return [f"{site}: no HTML pages (build the site first)"]
    math_pages = 0
    for page in pages:
        text = page.read_text(encoding="utf-8", errors="replace")
        for address in _LOADS.findall(text):
            if re.match(r"(?:https?:)?//", address):
                found.append(f"{page.relative_to(site)}: loads {address} from the network")
            elif "mathjax" in address.lower():
                math_pages += 1
                target = (page.parent / address.split("?")[0]).resolve()
                if not target.is_file():
                    found.append(f"{page.relative_to(site)}: {address} is not in the site")
    if math_pages == 0:
        found.append(f"{site}: no page loads MathJax (formulas would show as TeX)")
    return found


def main(argv: list[str]) -> int:
    site = Path(argv[1] if len(argv) > 1 else "docs/_build/html")
    found = problems(site)
    for line in found:
        print(line, file=sys.stderr)
    if not found:
        print(f"{site}: every script and stylesheet is local; MathJax ships with the site")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
