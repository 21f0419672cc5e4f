"use strict";
// Time plots of the last `windowS` seconds on a <canvas>: fixed-size ring buffers (no
// growth over an hour), samples closer than windowS / capacity are skipped, redrawn at
// most `fps` times a second.
class TimePlot {
  constructor(canvas, names, colors, windowS = 30, capacity = 2000) {
    this.canvas = canvas;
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
    const c = this.canvas, g = c.getContext("2d");
    const w = c.width, h = c.height;
    g.clearRect(0, 0, w, h);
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
    this.v.forEach((arr, k) => {
      g.strokeStyle = this.colors[k]; g.lineWidth = 1.2; g.beginPath();
      let pen = false;
      for (let j = 0; j < n; j++) {
        const i = (s + j) % cap, x = arr[i];
        if (!isFinite(x)) { pen = false; continue; }
        if (pen) g.lineTo(X(this.t[i]), Y(x)); else { g.moveTo(X(this.t[i]), Y(x)); pen = true; }
      }
      g.stroke();
      g.fillStyle = this.colors[k]; g.fillText(this.names[k], w - 60 + 0 * k, 10 + 11 * k);
    });
  }
}
window.TimePlot = TimePlot;
