// Typeset the formulas that pymdownx.arithmatex (generic mode) leaves as \( ... \) and
// \[ ... \] in <span|div class="arithmatex">, with the KaTeX vendored beside this file
// (scripts/vendor_katex.py): no CDN, and it works opened from disk (file://).
(function () {
  function typeset() {
    if (typeof renderMathInElement !== "function") return;
    document.querySelectorAll(".arithmatex").forEach(function (el) {
      renderMathInElement(el, {
        delimiters: [
          { left: "\\(", right: "\\)", display: false },
          { left: "\\[", right: "\\]", display: true }
        ],
        throwOnError: false
      });
    });
  }
  if (typeof document$ !== "undefined" && document$.subscribe) {
    document$.subscribe(typeset);  // Material's instant navigation, when it is on
  } else if (document.readyState === "loading") {
    document.addEventListener("DOMContentLoaded", typeset);
  } else {
    typeset();
  }
})();
