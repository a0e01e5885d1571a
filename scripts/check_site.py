"""Render every page of the built site in headless Chromium and fail on what a reader would see.

    mkdocs build --strict --site-dir SITE
    python scripts/check_site.py SITE                      # every page at 390 and 1280 px
    python scripts/check_site.py SITE --widths 390 --screenshots shots/

Each page is opened from disk (``file://``, as a reader who downloaded the site would) at each
width and checked for:

* ``raw-role``: a Sphinx role (``:class:``, ``:meth:``, ``:func:`` ...) printed as text;
* ``stray-italics``: an ``<em>``/``<strong>`` glued to a word or starting/ending with a space,
  what asterisks such as ``v*`` or ``TTC*`` produce when they pair up;
* ``blockquote``: a blockquote in the text (a wrapped line starting with ``>``, such as
  "DRAC > 3 m/s²" inside a list item, turns into one; the docs use none on purpose);
* ``backslash-pipe``: a literal ``\\|`` (an escaped pipe inside a code span of a table);
* ``console-output``: a block of commands highlighted as a session's output (grey, no prompt);
* ``overflow``: the page scrolls sideways, or an element of the content is wider than its box
  and does not scroll with a visible scroll bar (a cut command line or table);
* ``offline``: a script, stylesheet, font or image loaded from the network (a CDN);
* ``link``: a link to a file of the site that does not exist or is a folder (from ``file://``
  a folder opens as a listing).

On the home page and on a page one folder down, the search is typed into and must return
results that open pages (``search``: from ``file://`` it needs the offline plugin's inlined index
and a worker that starts from disk, ``docs/javascripts/iframe-worker.js``).
The browser is driven through the DevTools protocol over a pipe (``--remote-debugging-pipe``),
with the standard library only. Exit status 1 when anything is found, 2 when no browser.
"""

from __future__ import annotations

import argparse
import base64
import fcntl
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from urllib.parse import unquote, urlsplit

BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
WIDTHS = (390, 1280)

# Runs in the page; returns a list of [kind, detail].
CHECKS_JS = r"""
(() => {
  const out = [];
  const content = document.querySelector('.md-content') || document.body;
  const root = content.querySelector('article') || content;
  const inPre = (n) => !!(n.parentElement && n.parentElement.closest('pre'));
  const short = (s) => s.replace(/\s+/g, ' ').trim().slice(0, 90);

  // Text outside code blocks (inline code included).
  const walker = document.createTreeWalker(root, NodeFilter.SHOW_TEXT);
  const roles = /:(?:py:)?(?:class|meth|func|data|mod|attr|exc|obj|const|ref|doc|term|any|math):/;
  while (walker.nextNode()) {
    const n = walker.currentNode;
    if (inPre(n)) continue;
    const t = n.textContent;
    // A role prints as text beside the code span it should have linked.
    if (roles.test(t) && !n.parentElement.closest('code')) out.push(['raw-role', short(t)]);
    if (t.includes('\\|')) out.push(['backslash-pipe', short(t)]);
  }

  // Emphasis glued to a word: the asterisks of v* or TTC* paired up.
  const before = (el) => {
    let p = el.previousSibling;
    while (p && !p.textContent) p = p.previousSibling;
    return p ? p.textContent.slice(-1) : '';
  };
  const after = (el) => {
    let p = el.nextSibling;
    while (p && !p.textContent) p = p.nextSibling;
    return p ? p.textContent.slice(0, 1) : '';
  };
  for (const el of root.querySelectorAll('em, strong')) {
    if (el.closest('pre, code, .doc-signature')) continue;
    const t = el.textContent;
    if (/^\s|\s$/.test(t) || /[\w)\]]/.test(before(el)) || /[\w(\[]/.test(after(el)))
      out.push(['stray-italics', short(before(el) + '<' + el.tagName.toLowerCase() + '>' + t)]);
  }

  // A block of commands that the highlighter took for a session's output (grey text).
  for (const el of root.querySelectorAll('pre > code'))
    if (el.querySelector('.go') && !el.querySelector('.gp'))
      out.push(['console-output', short(el.textContent)]);

  for (const el of root.querySelectorAll('blockquote'))
    out.push(['blockquote', (el.closest('li') ? 'inside a list: ' : '') + short(el.textContent)]);

  // Overflow: the page scrolls sideways, or an element is cut.
  const de = document.documentElement;
  if (de.scrollWidth > de.clientWidth + 1)
    out.push(['overflow', `page is ${de.scrollWidth} px wide in a ${de.clientWidth} px window`]);
  const alpha = (c) => {
    const m = /rgba?\(([^)]+)\)/.exec(c || '');
    if (!m) return c && c !== 'transparent' ? 1 : 0;
    const p = m[1].split(',');
    return p.length > 3 ? parseFloat(p[3]) : 1;
  };
  for (const el of content.querySelectorAll('*')) {
    if (el.clientWidth === 0 || el.scrollWidth <= el.clientWidth + 1) continue;
    // Visually hidden boxes (a 1 px clip, as KaTeX's MathML copy for screen readers).
    if (el.clientWidth <= 2 || el.closest('.md-sidebar, .md-search, .katex-mathml')) continue;
    const cs = getComputedStyle(el);
    // What spills out of a box with overflow: visible is caught where it is clipped (a box
    // below) or where it widens the page (above).
    if (cs.overflowX === 'visible') continue;
    const scrolls = cs.overflowX === 'auto' || cs.overflowX === 'scroll';
    // A scroll bar counts as visible when it is full width (a "thin" one is the theme's,
    // faint until hovered) and its thumb is not (nearly) transparent.
    const thumb = (cs.scrollbarColor || '').startsWith('rgb')
      ? alpha(cs.scrollbarColor.split(/\)\s*/)[0] + ')') : 1;
    // Phones draw overlay scroll bars only while scrolling: there a scrolling box needs a
    // drawn cue (a background gradient: the scroll shadow) unless it has a classic bar.
    const bar = el.offsetHeight - el.clientHeight >= 8;
    const cue = /gradient/.test(cs.backgroundImage);
    const visible = scrolls && cs.scrollbarWidth === 'auto' && thumb >= 0.3 && (bar || cue);
    if (!visible) {
      const what = el.tagName.toLowerCase() + (el.className ? '.' + String(el.className).split(' ')[0] : '');
      out.push(['overflow', `${what} ${el.scrollWidth} px in ${el.clientWidth} px`
                + (scrolls ? ' (scroll bar not visible)' : ' (cut)') + ': ' + short(el.textContent)]);
    }
  }
  // Offline: nothing the page loads comes from the network (a CDN's script, font or image).
  for (const el of document.querySelectorAll('script[src], link[href], img[src], iframe[src]')) {
    const url = el.src || el.href;
    if (/^https?:/.test(url) && !(el.tagName === 'LINK' && !/stylesheet|preload|icon/.test(el.rel)))
      out.push(['offline', `${el.tagName.toLowerCase()} from ${url}`]);
  }
  const links = [...document.querySelectorAll('a[href]')].map((a) => a.href);
  return {findings: out, links};
})()
"""

SEARCH_JS = r"""
(async () => {
  const input = document.querySelector('input.md-search__input');
  if (!input) return 'no search box';
  input.focus();
  input.value = 'momentum';
  for (const type of ['focus', 'input', 'keyup'])
    input.dispatchEvent(new Event(type, {bubbles: true}));
  for (let i = 0; i < 100; i++) {
    await new Promise((r) => setTimeout(r, 100));
    const hits = [...document.querySelectorAll('.md-search-result__item a[href]')];
    if (hits.length) return hits.map((a) => a.href);
  }
  const meta = document.querySelector('.md-search-result__meta');
  return meta ? meta.textContent : 'no results';
})()
"""


def find_browser() -> str | None:
    for name in BROWSERS:
        if path := shutil.which(name):
            return path
    return None


class Browser:
    """Headless Chromium driven over ``--remote-debugging-pipe`` (fds 3 and 4)."""

    def __init__(self, binary: str):
        self.profile = tempfile.mkdtemp(prefix="check_site_")
        to_r, self._to = os.pipe()
        self._from, from_w = os.pipe()
        # Above 4, so that bash's redirections below never close what they just opened.
        to_r, from_w = (self._high(fd) for fd in (to_r, from_w))
        args = [binary, "--headless", "--no-sandbox", "--disable-gpu",
                "--remote-debugging-pipe", f"--user-data-dir={self.profile}",
                "--no-first-run", "--no-default-browser-check", "about:blank"]
        # bash puts the pipes on the fds Chromium reads (3) and writes (4).
        self.proc = subprocess.Popen(
            ["bash", "-c", f'exec "$0" "$@" 3<&{to_r} 4>&{from_w} {to_r}<&- {from_w}>&-', *args],
            pass_fds=(to_r, from_w), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.close(to_r)
        os.close(from_w)
        self._buf = b""
        self._id = 0
        self._events: list[dict] = []
        target = self.call("Target.createTarget", url="about:blank")["targetId"]
        self.session = self.call("Target.attachToTarget", targetId=target,
                                 flatten=True)["sessionId"]
        self.call("Page.enable", session=True)
        self.call("Runtime.enable", session=True)

    @staticmethod
    def _high(fd: int) -> int:
        high = fcntl.fcntl(fd, fcntl.F_DUPFD, 5)
        os.close(fd)
        return high

    def _read(self) -> dict:
        while b"\0" not in self._buf:
            chunk = os.read(self._from, 1 << 16)
            if not chunk:
                raise RuntimeError("the browser closed the DevTools pipe")
            self._buf += chunk
        msg, self._buf = self._buf.split(b"\0", 1)
        return json.loads(msg)

    def call(self, method: str, session: bool = False, **params) -> dict:
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params}
        if session:
            msg["sessionId"] = self.session
        os.write(self._to, json.dumps(msg).encode() + b"\0")
        while True:
            reply = self._read()
            if reply.get("id") == self._id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})
            self._events.append(reply)

    def wait_event(self, method: str, timeout: float = 30.0) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for i, e in enumerate(self._events):
                if e.get("method") == method:
                    del self._events[: i + 1]
                    return
            self._events.append(self._read())
        raise TimeoutError(method)

    def open(self, url: str, width: int) -> None:
        self.call("Emulation.setDeviceMetricsOverride", session=True, width=width, height=900,
                  deviceScaleFactor=1, mobile=width < 600)
        self._events.clear()
        self.call("Page.navigate", session=True, url=url)
        self.wait_event("Page.loadEventFired")
        time.sleep(0.2)  # the theme's scripts lay out tables and code after load

    def evaluate(self, expression: str):
        result = self.call("Runtime.evaluate", session=True, expression=expression,
                           returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in result:
            raise RuntimeError(json.dumps(result["exceptionDetails"])[:500])
        return result["result"].get("value")

    def screenshot(self, path: Path) -> None:
        data = self.call("Page.captureScreenshot", session=True, captureBeyondViewport=True,
                         format="png")["data"]
        path.write_bytes(base64.b64decode(data))

    def close(self) -> None:
        try:
            self.call("Browser.close")
        except (RuntimeError, OSError):
            pass
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        shutil.rmtree(self.profile, ignore_errors=True)


def bad_link(href: str, site: Path) -> str | None:
    """Why a link into the site does not open a page from disk (None when it does)."""
    parts = urlsplit(href)
    if parts.scheme != "file":
        return None
    path = Path(unquote(parts.path))
    if site.resolve() not in path.resolve().parents:
        return f"{href} leaves the site"
    if path.is_dir():
        return f"{href} is a folder"
    if not path.is_file():
        return f"{href} does not exist"
    return None


def check(site: Path, widths=WIDTHS, screenshots: Path | None = None,
          browser: str | None = None) -> list[str]:
    """Every finding on every page of ``site``, as ``page @ width: kind: detail`` lines."""
    binary = browser or find_browser()
    if binary is None:
        raise FileNotFoundError("no Chromium found (tried " + ", ".join(BROWSERS) + ")")
    site = site.resolve()
    pages = sorted(p for p in site.rglob("*.html") if p.name != "404.html"
                   and not p.relative_to(site).parts[0].startswith("assets"))
    if not pages:
        raise FileNotFoundError(f"no pages in {site}")
    found: list[str] = []
    b = Browser(binary)
    try:
        for page in pages:
            name = str(page.relative_to(site))
            for width in widths:
                b.open(page.as_uri(), width)
                result = b.evaluate(CHECKS_JS)
                for kind, detail in result["findings"]:
                    found.append(f"{name} @ {width}px: {kind}: {detail}")
                if width == widths[0]:
                    for href in sorted(set(result["links"])):
                        if why := bad_link(href, site):
                            found.append(f"{name}: link: {why}")
                if screenshots is not None:
                    screenshots.mkdir(parents=True, exist_ok=True)
                    b.screenshot(screenshots / f"{name.replace('/', '_')[:-5]}_{width}.png")
        # Search from the home page and from a page one folder down: results that open pages.
        for page in [site / "index.html", *(p for p in pages if p.parent != site)][:2]:
            name = str(page.relative_to(site))
            b.open(page.as_uri(), widths[-1])
            hits = b.evaluate(SEARCH_JS)
            if not isinstance(hits, list):
                found.append(f"{name}: search: no results for 'momentum' ({' '.join(hits.split())})")
                continue
            for href in sorted(set(hits)):
                if why := bad_link(href, site):
                    found.append(f"{name}: search result: {why}")
    finally:
        b.close()
    return found


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("site", type=Path, help="the built site (mkdocs build --site-dir)")
    parser.add_argument("--widths", type=int, nargs="+", default=list(WIDTHS),
                        help="window widths in px (default: 390 1280)")
    parser.add_argument("--screenshots", type=Path, help="write a full-page PNG per page and width")
    parser.add_argument("--browser", help="the Chromium binary (default: found on PATH)")
    args = parser.parse_args(argv)
    try:
        found = check(args.site, args.widths, args.screenshots, args.browser)
    except FileNotFoundError as exc:
        print(exc, file=sys.stderr)
        return 2
    for line in found:
        print(line)
    print(f"{len(found)} finding(s)", file=sys.stderr)
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
