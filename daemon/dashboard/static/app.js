"use strict";
// The dashboard page: one WebSocket to the dashboard server; status, events and preview
// frames in, commands out. `window.foveate` exposes what the page shows, for tests.
(() => {
  const $ = (id) => document.getElementById(id);
  const view = $("view"), g = view.getContext("2d");
  const DEG = 180 / Math.PI;
  const state = window.foveate = {
    frameSeq: null, frames: 0, meta: null, lastState: null, stateSeenAtMs: null,
    plotPoints: 0, events: 0, replies: [], lastLookAt: null, lastSetDesired: null,
    connected: false, info: null, faults: [], errors: [],
  };
  const plots = {
    error: new TimePlot($("plot-error"), ["error"], ["#c00"]),
    angles: new TimePlot($("plot-angles"), ["pan", "tilt"], ["#06c", "#c60"]),
    rates: new TimePlot($("plot-rates"), ["pan", "tilt"], ["#06c", "#c60"]),
    lateness: new TimePlot($("plot-lateness"), ["p99"], ["#555"]),
  };
  let ws = null, nextId = 1, lastFrameAtMs = 0, bitmap = null, lastStatus = null;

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
    c.textContent = text;
    c.className = ok ? "ok" : "warn";
  }

  function onText(m) {
    if (m.type === "info" || m.type === "conn") {
      state.info = m;
      $("endpoints").textContent =
        `status ${m.status_endpoint} · commands ${m.commands_endpoint} · preview ${m.preview_endpoint}`;
      if (m.rig_name) $("rig-name").textContent = m.rig_name;
      document.body.classList.toggle("read-only", !!m.read_only);
      if (m.connected) setConn(true, "connected");
      else setConn(false, `no daemon at ${m.status_endpoint}`);
    } else if (m.type === "status" || m.type === "snapshot") {
      onStatus(m.msg);
    } else if (m.type === "event") {
      onEvent(m.msg);
    } else if (m.type === "reply") {
      state.replies.push(m);
      if (state.replies.length > 50) state.replies.shift();
      $("reply").textContent = m.ok ? `ok: ${JSON.stringify(m.result).slice(0, 160)}` : `refused: ${m.error}`;
    }
  }

  function onStatus(s) {
    lastStatus = s;
    if (!state.connected) setConn(true, "connected");
    if (s.rig_name) $("rig-name").textContent = s.rig_name;
    if (s.state !== state.lastState) {
      state.lastState = s.state;
      state.stateSeenAtMs = performance.timeOrigin + performance.now();
    }
    $("state").textContent = s.state;
    $("controller").textContent = s.controller;
    $("error-px").textContent = s.error_px === null ? "—" : `${s.error_px.toFixed(2)} px`;
    $("paused-flag").hidden = !s.paused;
    const t = s.t_mono_ns / 1e9;
    plots.error.push(t, [s.error_px]);
    plots.angles.push(t, s.theta_rad.map((x) => x * DEG));
    plots.rates.push(t, s.theta_dot_rad_s.map((x) => x * DEG));
    plots.lateness.push(t, [s.loop.lateness_p99_us]);
    state.plotPoints = plots.error.received;
    state.faults = s.faults;
    const banner = $("fault-banner");
    if (s.faults && s.faults.length) {
      banner.hidden = false;
      $("fault-text").textContent = s.faults.join("; ");
      const id = servoOf(s.faults.join(" "));
      $("fault-servo").textContent = id === null ? "" : id;
    } else banner.hidden = true;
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

  async function onFrame(buf) {
    const dv = new DataView(buf);
    const n = dv.getUint32(0);
    const meta = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 4, n)));
    const blob = new Blob([new Uint8Array(buf, 4 + n)], { type: "image/jpeg" });
    let bmp;
    try { bmp = await createImageBitmap(blob); } catch (err) { return; }
    if (state.meta && meta.seq <= state.meta.seq) { bmp.close(); return; }
    if (bitmap) bitmap.close();
    bitmap = bmp;
    state.meta = meta;
    state.frameSeq = meta.seq;
    state.frames += 1;
    lastFrameAtMs = performance.now();
    $("frame-seq").textContent = meta.seq;
    drawView();
  }

  function drawView() {
    const meta = state.meta;
    if (!bitmap || !meta) return;
    if (view.width !== meta.full_width_px || view.height !== meta.full_height_px) {
      view.width = meta.full_width_px; view.height = meta.full_height_px;
    }
    // The canvas works in captured (full-resolution) pixels whatever the JPEG size.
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

  let lastDraw = 0;
  function animate(now) {
    if (now - lastDraw > 100) {
      lastDraw = now;
      for (const p of Object.values(plots)) p.draw();
      $("stale").hidden = !(state.meta && now - lastFrameAtMs > 1000);
    }
    requestAnimationFrame(animate);
  }
  requestAnimationFrame(animate);
  connect();
})();
