"use strict";
// Time plots of the last `windowS` seconds on a <canvas>: fixed-size ring buffers (no
// growth over an hour), samples closer than windowS / capacity are skipped; `draw()` (the
// page calls it at a bounded rate) redraws only when a sample came since the last one.
class TimePlot {
  constructor(canvas, names, colors, windowS = 30, capacity = 2000) {
    this.canvas = canvas;
    // Opaque: the compositor copies it without blending (the figure is white anyway).
    this.g = canvas.getContext("2d", { alpha: false });
    this.g.fillStyle = "#fff";
    this.g.fillRect(0, 0, canvas.width, canvas.height);
    this.names = names;
    this.colors = colors;
    this.windowS = windowS;
    this.capacity = capacity;
    this.minDt = windowS / capacity;
    this.t = new Float64Array(capacity);
    this.v = names.map(() => new Float64Array(capacity));
    this.start = 0;
    this.count = 0;
    this.received = 0;
    this.dirty = false;
  }
  push(tS, values) {
    this.received += 1;
    const n = this.count;
    if (n > 0 && tS - this.t[(this.start + n - 1) % this.capacity] < this.minDt) return;
    const i = (this.start + n) % this.capacity;
    this.t[i] = tS;
    values.forEach((x, k) => { this.v[k][i] = (x === null || x === undefined) ? NaN : x; });
    if (n < this.capacity) this.count += 1; else this.start = (this.start + 1) % this.capacity;
    while (this.count > 0 && this.t[this.start] < tS - this.windowS) {
      this.start = (this.start + 1) % this.capacity;
      this.count -= 1;
    }
    this.dirty = true;
  }
  draw() {
    if (!this.dirty) return;
    this.dirty = false;
    const c = this.canvas, g = this.g;
    const w = c.width, h = c.height;
    g.fillStyle = "#fff";
    g.fillRect(0, 0, w, h);
    if (this.count === 0) return;
    const cap = this.capacity, s = this.start, n = this.count;
    const tEnd = this.t[(s + n - 1) % cap], t0 = tEnd - this.windowS;
    let lo = Infinity, hi = -Infinity;
    for (const arr of this.v) for (let j = 0; j < n; j++) {
      const x = arr[(s + j) % cap];
      if (x < lo) lo = x; if (x > hi) hi = x;
    }
    if (!isFinite(lo)) return;
    if (hi - lo < 1e-9) { hi += 1; lo -= 1; }
    const pad = (hi - lo) * 0.08; lo -= pad; hi += pad;
    const X = (t) => 40 + (t - t0) / this.windowS * (w - 45);
    const Y = (x) => h - 14 - (x - lo) / (hi - lo) * (h - 20);
    g.strokeStyle = "#ddd"; g.fillStyle = "#666"; g.font = "10px sans-serif";
    g.beginPath(); g.moveTo(40, Y(lo + pad)); g.lineTo(w, Y(lo + pad)); g.stroke();
    g.fillText((hi - pad).toPrecision(3), 2, Y(hi - pad) + 4);
    g.fillText((lo + pad).toPrecision(3), 2, Y(lo + pad) + 4);
    g.fillText("-30 s", 40, h - 2); g.fillText("now", w - 24, h - 2);
    // Per pixel column: its first sample, its min and max, its last; the path has at
    // most four vertices per column whatever the sample rate.
    this.v.forEach((arr, k) => {
      g.strokeStyle = this.colors[k]; g.lineWidth = 1; g.beginPath();
      let pen = false, col = -1, first = 0, mn = 0, mx = 0, last = 0;
      const flush = () => {
        if (col < 0) return;
        if (pen) g.lineTo(col, Y(first)); else { g.moveTo(col, Y(first)); pen = true; }
        if (mn !== mx) { g.lineTo(col, Y(mn)); g.lineTo(col, Y(mx)); g.lineTo(col, Y(last)); }
      };
      for (let j = 0; j < n; j++) {
        const i = (s + j) % cap, x = arr[i];
        if (!isFinite(x)) { flush(); col = -1; pen = false; continue; }
        const c = Math.round(X(this.t[i]));
        if (c !== col) { flush(); col = c; first = mn = mx = last = x; continue; }
        if (x < mn) mn = x;
        if (x > mx) mx = x;
        last = x;
      }
      flush();
      g.stroke();
      g.fillStyle = this.colors[k]; g.fillText(this.names[k], w - 60, 10 + 11 * k);
    });
  }
}
window.TimePlot = TimePlot;
