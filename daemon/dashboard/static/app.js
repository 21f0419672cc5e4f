"use strict";
// The dashboard page: one WebSocket to the dashboard server; status, events and preview
// frames in, commands out. `window.foveate` exposes what the page shows, for tests.
//
// What a message costs: a status sample is parsed and pushed into the plots' ring buffers,
// nothing else; what changes rarely (state, pause, faults, controller) is written to the
// DOM at the next animation frame; numbers that change with every sample are written at
// most TEXT_HZ times a second and the plots redrawn at most PLOT_HZ, in the render of the
// next preview frame (without frames, a timer asks for that render when they are due: no
// render is requested for a sample alone); a preview frame is
// decoded off the main thread (ImageDecoder on the message's bytes: no Blob, which costs
// a round trip through the browser process; createImageBitmap instead once ImageDecoder
// failed on a frame that createImageBitmap decoded) only when the previous decode is done (the
// newest waiting frame wins) and drawn at the next animation frame (opaque canvas); once
// drawn, the page acknowledges it ({"ack": seq}) and only then does the server send the
// next (flow control: frames the page could not draw are not sent at all). Frames come in
// the order the daemon published them, never one sent before: a frame whose
// seq equals the last one taken is a duplicate (dropped and acknowledged), and a lower seq
// means the daemon or its camera started again (taken: the page goes on from it, it does
// not wait for the old numbers). A frame that cannot be decoded is dropped and
// acknowledged. A hidden tab
// decodes and draws nothing, so it acknowledges nothing (the plots still receive every
// sample) and catches up when shown. All DOM writes skip values that did not change.
(() => {
  const $ = (id) => document.getElementById(id);
  const view = $("view"), g = view.getContext("2d", { alpha: false });
  const DEG = 180 / Math.PI;
  const TEXT_HZ = 10, PLOT_HZ = 5, STALE_MS = 1000;
  const state = window.foveate = {
    frameSeq: null, frames: 0, meta: null, lastState: null, stateSeenAtMs: null,
    plotPoints: 0, events: 0, replies: [], lastLookAt: null, lastSetDesired: null,
    connected: false, info: null, faults: [], errors: [], messages: 0, renders: 0,
  };
  const plots = {
    error: new TimePlot($("plot-error"), ["error"], ["#c00"]),
    angles: new TimePlot($("plot-angles"), ["pan", "tilt"], ["#06c", "#c60"]),
    rates: new TimePlot($("plot-rates"), ["pan", "tilt"], ["#06c", "#c60"]),
    lateness: new TimePlot($("plot-lateness"), ["p99"], ["#555"]),
  };
  let ws = null, nextId = 1, lastFrameAtMs = 0, bitmap = null, lastStatus = null;
  let pendingFrame = null, decoding = false, viewDirty = false, statusDirty = false;
  let textDirty = false, lastTextMs = -Infinity, lastPlotMs = -Infinity, lastStale = null;
  let rafId = null, timerId = null, timerDue = Infinity, lastKey = null, ackSeq = null;
  // The meta of the last frame decoded (drawn next: bitmap); state.meta and
  // state.frameSeq are those of the frame on screen.
  let bitmapMeta = null;
  // WebCodecs decodes the message's bytes; createImageBitmap needs a Blob (a round trip
  // through the browser process per frame), used where there is no ImageDecoder or once
  // it failed on a frame that createImageBitmap could decode.
  let useDecoder = typeof ImageDecoder === "function";
  // The times of the last status samples (topic status) received, for tests: none is lost.
  const sampleTimes = new Float64Array(1024);
  let sampleCount = 0;
  state.samplesBetween = (t0Ns, t1Ns) => {
    let n = 0;
    for (let i = 0; i < Math.min(sampleCount, sampleTimes.length); i++) {
      if (sampleTimes[i] >= t0Ns && sampleTimes[i] <= t1Ns) n += 1;
    }
    return n;
  };

  // What went wrong in the page (the last 50, for tests), also on the console.
  function problem(text) {
    console.warn(text);
    state.errors.push(text);
    if (state.errors.length > 50) state.errors.shift();
  }

  // DOM writes only when the value changes: a write of the same text still relayouts.
  const shown = new Map();
  function setText(id, text) {
    if (shown.get(id) === text) return;
    shown.set(id, text);
    $(id).textContent = text;
  }
  function setHidden(id, hidden) {
    const el = $(id);
    if (el.hidden !== hidden) el.hidden = hidden;
  }

  function connect() {
    const proto = location.protocol === "https:" ? "wss:" : "ws:";
    ws = new WebSocket(`${proto}//${location.host}/ws`);
    ws.binaryType = "arraybuffer";
    ws.onmessage = (ev) => {
      if (typeof ev.data === "string") onText(JSON.parse(ev.data)); else onFrame(ev.data);
    };
    ws.onclose = () => {
      setConn(false, "dashboard server gone: reconnecting…");
      setTimeout(connect, 1000);
    };
  }

  function setConn(ok, text) {
    state.connected = ok;
    const c = $("conn");
    setText("conn", text);
    const cls = ok ? "ok" : "warn";
    if (c.className !== cls) c.className = cls;
  }

  function onText(m) {
    state.messages += 1;
    if (m.type === "batch") {
      for (const x of m.msgs) onText(x);
      return;
    }
    if (m.type === "info" || m.type === "conn") {
      state.info = m;
      setText("endpoints",
        `status ${m.status_endpoint} · commands ${m.commands_endpoint} · preview ${m.preview_endpoint}`);
      if (m.rig_name) setText("rig-name", m.rig_name);
      document.body.classList.toggle("read-only", !!m.read_only);
      if (m.connected) setConn(true, "connected");
      else setConn(false, `no daemon at ${m.status_endpoint}`);
    } else if (m.type === "status" || m.type === "snapshot") {
      if (m.type === "status") sampleTimes[sampleCount++ % sampleTimes.length] = m.msg.t_mono_ns;
      onStatus(m.msg);
    } else if (m.type === "event") {
      onEvent(m.msg);
    } else if (m.type === "reply") {
      state.replies.push(m);
      if (state.replies.length > 50) state.replies.shift();
      const said = m.ok ? `ok: ${JSON.stringify(m.result).slice(0, 160)}` : `refused: ${m.error}`;
      setText("reply", m.late ? `late reply (after the timeout): ${said}` : said);
    }
  }

  function onStatus(s) {
    lastStatus = s;
    if (!state.connected) setConn(true, "connected");
    if (s.state !== state.lastState) {
      state.lastState = s.state;
      state.stateSeenAtMs = performance.timeOrigin + performance.now();
    }
    const t = s.t_mono_ns / 1e9;
    plots.error.push(t, [s.error_px]);
    plots.angles.push(t, s.theta_rad.map((x) => x * DEG));
    plots.rates.push(t, s.theta_dot_rad_s.map((x) => x * DEG));
    plots.lateness.push(t, [s.loop.lateness_p99_us]);
    state.plotPoints = plots.error.received;
    state.faults = s.faults;
    textDirty = true;
    // A change of what the page shows as state is drawn at the next animation frame; a
    // sample that changes only numbers waits for the next text update.
    const key = `${s.state}|${s.paused}|${s.controller}|${s.rig_name}|${(s.faults || []).join(";")}`;
    if (key !== lastKey) { lastKey = key; statusDirty = true; schedule(); }
    else if (!framesFlowing()) schedule(Math.max(1, lastTextMs + 1000 / TEXT_HZ - performance.now()));
  }

  // While preview frames arrive, numbers and plots are drawn with them (one render for
  // all); without frames, a timer asks for the render when they are due.
  function framesFlowing() {
    return performance.now() - lastFrameAtMs < 250;
  }

  // What the last status says that changes rarely: written at the next animation frame.
  function showStatus(s) {
    if (s.rig_name) setText("rig-name", s.rig_name);
    setText("state", s.state);
    setText("controller", s.controller);
    setHidden("paused-flag", !s.paused);
    if (s.faults && s.faults.length) {
      setHidden("fault-banner", false);
      const text = s.faults.join("; ");
      setText("fault-text", text);
      const id = servoOf(text);
      setText("fault-servo", id === null ? "" : String(id));
    } else setHidden("fault-banner", true);
  }

  function servoOf(text) {
    const m = /(?:servo|id)\s*(\d+)/i.exec(text);
    return m ? Number(m[1]) : Number($("reboot-id").value);
  }

  function onEvent(e) {
    state.events += 1;
    const li = document.createElement("li");
    const what = e.kind === "state" ? `${e.old} → ${e.new}: ${e.reason}` :
      `${e.kind} ${JSON.stringify(Object.fromEntries(Object.entries(e).filter(([k]) => !["schema", "kind"].includes(k)))).slice(0, 120)}`;
    li.textContent = `${new Date().toLocaleTimeString()} ${what}`;
    const list = $("events");
    list.insertBefore(li, list.firstChild);
    while (list.children.length > 200) list.removeChild(list.lastChild);
  }

  function onFrame(buf) {
    pendingFrame = buf; // the newest wins; an older one waiting is dropped
    if (!decoding && !document.hidden) decodeNext();
  }

  async function decodeNext() {
    const buf = pendingFrame;
    if (!buf) return;
    pendingFrame = null;
    decoding = true;
    try {
      let meta, jpeg;
      try {
        const n = new DataView(buf).getUint32(0);
        meta = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 4, n)));
        jpeg = new Uint8Array(buf, 4 + n);
        if (!Number.isSafeInteger(meta.seq) || meta.seq < 0) throw new Error(`seq ${meta.seq}`);
      } catch (err) {
        problem(`unreadable preview frame: ${err}`);
        ack(0); // the server sends the next frame whatever the number
        return;
      }
      // A lower seq is a source that started again (taken); only an equal one is a
      // duplicate.
      if (bitmapMeta && meta.seq === bitmapMeta.seq) { ack(meta.seq); return; }
      let bmp;
      try { bmp = await decodeJpeg(jpeg); } catch (err) {
        problem(`preview frame ${meta.seq} could not be decoded: ${err}`);
        ack(meta.seq);
        return;
      }
      if (bitmap) bitmap.close();
      bitmap = bmp;
      bitmapMeta = meta;
      lastFrameAtMs = performance.now();
      viewDirty = true;
      ackSeq = meta.seq; // acknowledged once drawn
      schedule();
    } finally {
      decoding = false;
      if (pendingFrame && !document.hidden) decodeNext();
    }
  }

  // ImageDecoder, else (none, or it failed) createImageBitmap. A JPEG neither decodes is
  // a bad frame (it throws; ImageDecoder stays in use); one only ImageDecoder fails on
  // means ImageDecoder does not work here: the following frames go to createImageBitmap.
  async function decodeJpeg(bytes) {
    if (!useDecoder) return createImageBitmap(new Blob([bytes], { type: "image/jpeg" }));
    let failure;
    try {
      const dec = new ImageDecoder({ data: bytes, type: "image/jpeg" });
      try { return (await dec.decode()).image; } finally { dec.close(); }
    } catch (err) { failure = err; }
    const bmp = await createImageBitmap(new Blob([bytes], { type: "image/jpeg" }));
    useDecoder = false;
    problem(`ImageDecoder failed (${failure}): createImageBitmap from now on`);
    return bmp;
  }

  // The server sends this page its next preview frame when it has drawn the last one.
  function ack(seq) {
    if (ws && ws.readyState === WebSocket.OPEN) ws.send(`{"ack":${seq}}`);
  }

  // One animation frame draws what is due; work not yet due is scheduled by a timer, so
  // that no frame is requested while nothing changes.
  function schedule(delayMs = 0) {
    if (rafId !== null || document.hidden) return;
    if (delayMs > 0) {
      const due = performance.now() + delayMs;
      if (timerId !== null) {
        if (timerDue <= due) return;
        clearTimeout(timerId);
      }
      timerDue = due;
      timerId = setTimeout(() => { timerId = null; timerDue = Infinity; schedule(); }, delayMs);
      return;
    }
    rafId = requestAnimationFrame(render);
  }

  function render(now) {
    rafId = null;
    state.renders += 1;
    if (statusDirty && lastStatus) { statusDirty = false; showStatus(lastStatus); }
    if (viewDirty) {
      viewDirty = false;
      try { drawView(); } catch (err) { problem(`drawing the camera view failed: ${err}`); }
    }
    if (ackSeq !== null) { ack(ackSeq); ackSeq = null; }
    let wait = Infinity;
    if (textDirty) {
      if (now - lastTextMs >= 1000 / TEXT_HZ) {
        textDirty = false;
        lastTextMs = now;
        const s = lastStatus;
        if (s) setText("error-px", s.error_px === null ? "—" : `${s.error_px.toFixed(2)} px`);
        if (state.meta) setText("frame-seq", String(state.meta.seq));
      } else wait = Math.min(wait, lastTextMs + 1000 / TEXT_HZ - now);
    }
    const plotsDirty = Object.values(plots).some((p) => p.dirty);
    if (plotsDirty) {
      if (now - lastPlotMs >= 1000 / PLOT_HZ) {
        lastPlotMs = now;
        for (const p of Object.values(plots)) p.draw();
      } else wait = Math.min(wait, lastPlotMs + 1000 / PLOT_HZ - now);
    }
    checkStale(now);
    if (wait < Infinity && !framesFlowing()) schedule(Math.max(1, wait));
  }

  function checkStale(now) {
    const stale = !!(state.meta && now - lastFrameAtMs > STALE_MS);
    if (stale !== lastStale) { lastStale = stale; setHidden("stale", !stale); }
  }
  // Frames that stop are noticed without any message arriving.
  setInterval(() => { if (!document.hidden) checkStale(performance.now()); }, 250);

  document.addEventListener("visibilitychange", () => {
    if (document.hidden) return;
    statusDirty = textDirty = true;
    for (const p of Object.values(plots)) p.dirty = p.count > 0;
    if (pendingFrame && !decoding) decodeNext();
    schedule();
  });

  // Draws the last decoded frame; from now on it is the frame on screen (the one a click
  // refers to).
  function drawView() {
    const meta = bitmapMeta;
    if (!bitmap || !meta) return;
    state.meta = meta;
    state.frameSeq = meta.seq;
    state.frames += 1;
    // The canvas works in captured (full-resolution) pixels whatever the JPEG size (a
    // smaller canvas, scaled by the page, moves the scaling to the compositor: no cheaper).
    if (view.width !== meta.full_width_px || view.height !== meta.full_height_px) {
      view.width = meta.full_width_px; view.height = meta.full_height_px;
    }
    g.drawImage(bitmap, 0, 0, view.width, view.height);
    const d = meta.detection;
    if (d) {
      g.strokeStyle = "#0c0"; g.lineWidth = 2;
      const [x0, y0, x1, y1] = d.box_px;
      g.strokeRect(x0, y0, x1 - x0, y1 - y0);
    }
    const des = meta.desired_px || (lastStatus && lastStatus.desired_px);
    if (des) {
      g.strokeStyle = "#d4a000"; g.lineWidth = 2; g.beginPath();
      g.moveTo(des[0] - 10, des[1]); g.lineTo(des[0] + 10, des[1]);
      g.moveTo(des[0], des[1] - 10); g.lineTo(des[0], des[1] + 10); g.stroke();
    }
    if (meta.predicted_px) {
      g.strokeStyle = "#08f"; g.lineWidth = 2; g.beginPath();
      g.arc(meta.predicted_px[0], meta.predicted_px[1], 7, 0, 2 * Math.PI); g.stroke();
    }
    g.fillStyle = "rgba(0,0,0,.55)"; g.fillRect(0, 0, 170, 22);
    g.fillStyle = "#fff"; g.font = "14px sans-serif";
    g.fillText(`${meta.state || ""} #${meta.seq}`, 6, 16);
  }

  function send(cmd, args = {}) {
    const id = nextId++;
    const msg = { id, cmd, ...args };
    if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(msg));
    return msg;
  }
  state.send = send;

  view.addEventListener("click", (ev) => {
    const meta = state.meta;
    if (!meta) return;
    const r = view.getBoundingClientRect();
    // Page pixels → pixels of the captured frame, whatever size the page shows it at.
    const u = (ev.clientX - r.left) / r.width * meta.full_width_px;
    const v = (ev.clientY - r.top) / r.height * meta.full_height_px;
    if (!(u >= 0 && v >= 0 && u < meta.full_width_px && v < meta.full_height_px)) return;
    if (ev.shiftKey) state.lastSetDesired = send("set_desired", { u_px: u, v_px: v });
    else state.lastLookAt = send("look_at", { u_px: u, v_px: v, frame_seq: meta.seq });
  });
  $("btn-pause").onclick = () => send("pause");
  $("btn-resume").onclick = () => send("resume");
  $("fault-resume").onclick = () => send("resume");
  $("btn-home").onclick = () => send("home");
  $("btn-torque-off").onclick = () => send("torque_off");
  $("btn-controller").onclick = () => send("set_controller", { controller: $("sel-controller").value });
  $("btn-reboot").onclick = () => send("reboot_servo", { servo_id: Number($("reboot-id").value) });
  $("fault-reboot").onclick = () => send("reboot_servo", { servo_id: servoOf($("fault-text").textContent) });

  connect();
})();
