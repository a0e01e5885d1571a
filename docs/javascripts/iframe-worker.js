/* A Web Worker stand-in for pages opened from disk (file://), where browsers refuse to start
 * workers: the worker's script runs in a hidden same-origin iframe and messages are passed
 * between the two windows. The theme's search runs in a worker; with this file the search
 * works offline. Loaded as the theme's "iframe-worker" polyfill (mkdocs.yml: extra.polyfills),
 * in place of the copy Material's offline plugin would fetch from a CDN. */
(function () {
  "use strict";
  if (location.protocol !== "file:") return;

  class IFrameWorker extends EventTarget {
    constructor(url) {
      super();
      this.onmessage = null;
      this.onerror = null;
      this._pending = [];
      this._frame = document.createElement("iframe");
      this._frame.hidden = true;
      this._frame.setAttribute("aria-hidden", "true");
      (document.body || document.documentElement).appendChild(this._frame);
      const win = this._frame.contentWindow;
      this._win = win;
      // What the worker's script sends with postMessage arrives here.
      win.postMessage = (data) => this._emit("message", data);
      win.importScripts = () => {
        throw new Error("importScripts is not available from disk");
      };
      const script = win.document.createElement("script");
      script.src = new URL(url, location.href).href;
      script.onload = () => {
        const pending = this._pending;
        this._pending = null;
        pending.forEach((data) => this.postMessage(data));
      };
      script.onerror = (err) => this._emit("error", err);
      win.document.head.appendChild(script);
    }

    _emit(type, data) {
      const event = type === "message" ? new MessageEvent("message", { data }) : new Event(type);
      this.dispatchEvent(event);
      const handler = type === "message" ? this.onmessage : this.onerror;
      if (typeof handler === "function") handler.call(this, event);
    }

    postMessage(data) {
      if (this._pending) {
        this._pending.push(data);
        return;
      }
      this._win.dispatchEvent(new this._win.MessageEvent("message", { data }));
    }

    terminate() {
      this._frame.remove();
    }
  }

  window.IFrameWorker = IFrameWorker;
  window.Worker = IFrameWorker;
})();
