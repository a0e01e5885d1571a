"""Vendor KaTeX into docs/javascripts/katex/, so the site typesets its math offline (no CDN).

    python scripts/vendor_katex.py            # fetch KATEX_VERSION with `npm pack`, unpack it
    python scripts/vendor_katex.py --check    # exit 1 if the vendored files are not that version

The site's formulas are written as ``$...$`` / ``$$...$$`` (pymdownx.arithmatex, generic mode:
the HTML keeps the TeX) and typeset in the browser by docs/javascripts/katex-init.js with the
vendored ``katex.min.js`` and ``contrib/auto-render.min.js``; ``katex.min.css`` loads the
woff2 fonts from ``fonts/`` beside it, which works from a web server and from ``file://``.
Only what the site loads is kept: the two scripts, the stylesheet, the woff2 fonts (every
browser the theme supports reads woff2, and picks it first) and KaTeX's licence.
"""

from __future__ import annotations

import argparse
import hashlib
import shutil
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEST = ROOT / "docs" / "javascripts" / "katex"
KATEX_VERSION = "0.16.22"
#: The files kept, relative to the npm package's ``package/`` folder (fonts added below).
FILES = ["dist/katex.min.js", "dist/katex.min.css", "dist/contrib/auto-render.min.js",
         "LICENSE"]


def kept(name: str) -> str | None:
    """Where a package file goes under DEST, or None if it is not kept."""
    if name in FILES:
        return name.removeprefix("dist/")
    if name.startswith("dist/fonts/") and name.endswith(".woff2"):
        return name.removeprefix("dist/")
    return None


def fetch(dest: Path = DEST) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run(["npm", "pack", f"katex@{KATEX_VERSION}", "--silent"], cwd=tmp,
                       check=True, stdout=subprocess.DEVNULL)
        tgz = next(Path(tmp).glob("katex-*.tgz"))
        if dest.exists():
            shutil.rmtree(dest)
        with tarfile.open(tgz) as tar:
            for member in tar.getmembers():
                target = kept(member.name.removeprefix("package/"))
                if target is None or not member.isfile():
                    continue
                out = dest / target
                out.parent.mkdir(parents=True, exist_ok=True)
                out.write_bytes(tar.extractfile(member).read())
    (dest / "VERSION").write_text(KATEX_VERSION + "\n")
    digest = hashlib.sha256()
    for path in sorted(p for p in dest.rglob("*") if p.is_file()):
        digest.update(path.relative_to(dest).as_posix().encode() + path.read_bytes())
    print(f"vendored KaTeX {KATEX_VERSION} into {dest.relative_to(ROOT)} "
          f"(sha256 of the tree {digest.hexdigest()[:16]})")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true",
                        help="exit 1 unless the vendored files are KATEX_VERSION, complete")
    args = parser.parse_args(argv)
    if args.check:
        version = DEST / "VERSION"
        ok = (version.is_file() and version.read_text().strip() == KATEX_VERSION
              and all((DEST / f.removeprefix("dist/")).is_file() for f in FILES)
              and any((DEST / "fonts").glob("*.woff2")))
        if not ok:
            print(f"{DEST.relative_to(ROOT)} is not KaTeX {KATEX_VERSION}: run "
                  "python scripts/vendor_katex.py", file=sys.stderr)
        return 0 if ok else 1
    fetch()
    return 0


if __name__ == "__main__":
    sys.exit(main())
