// DPTracker console page: frames and events from the console's WebSocket; a drag starts a track.
// Plain JS, no build step, no outside resources. The box is sent in image pixels of the frame that
// was shown when the drag began (the image stays still while dragging), with that frame's stamp.
"use strict";
(() => {
  const token = new URLSearchParams(location.search).get("token");
  const socketUrl = `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`
    + (token ? `?token=${encodeURIComponent(token)}` : "");
  const BOX_COLORS = {TRACKING: "#2fbf4f", LOST: "#ff9a1f", SEARCHING: "#e600e6"};
  const MIN_DRAG_CSS_PX = 4;      // shorter drags are clicks
  const KEPT_TRACKS = 300;        // tracks kept for matching frames by stamp
  const PLOT_FRAMES = 200;
  const RECONNECT_MS = 2000;
  const BANNER_MS = 8000;
  const LABELS = {
    state: "state", track_id: "track id", fps: "processed fps", latency_median_ms: "latency median (ms)",
    latency_p95_ms: "latency p95 (ms)", inference_median_ms: "inference median (ms)",
    queue_wait_median_ms: "queue wait median (ms)", ros_overhead_median_ms: "ROS share median (ms)",
    ros_overhead_p95_ms: "ROS share p95 (ms)", frames_with_ground_truth: "frames with ground truth",
    bag_messages_written: "bag messages written", bag_messages_dropped: "bag messages dropped",
    frames_received: "frames received", frames_processed: "frames processed", frames_dropped: "frames dropped",
    frames_rejected: "frames rejected", score: "score", cle_mean_px: "CLE mean (px)",
    success_rate: "success rate", recording: "recording (bag)", last_input_error: "last input error",
  };

  // A key without a label of its own, readable: decode_median_ms -> "decode median (ms)".
  const readable = (key) => key.replace(/_(ms|px)$/, " ($1)").replaceAll("_", " ");

  const $ = (id) => document.getElementById(id);
  const frameCanvas = $("frame"), overlay = $("overlay"), plot = $("plot");
  const frameContext = frameCanvas.getContext("2d"), overlayContext = overlay.getContext("2d");

  // Everything the page knows; the browser tests read it as window.dptrackerConsole.
  const page = {
    socket: null, viewer: null, shown: null, pending: null, decoding: false, drag: null,
    tracks: new Map(), latestTrack: null, errors: new Map(), series: [], seriesTrack: 0,
    cleThreshold: 20, lastInit: null, lastResult: null, refusals: [], overlayBox: null, overlayMatched: false,
  };
  window.dptrackerConsole = page;

  const stampKey = (stamp) => `${stamp.sec}.${String(stamp.nanosec).padStart(9, "0")}`;
  const stampBefore = (a, b) => a.sec < b.sec || (a.sec === b.sec && a.nanosec <= b.nanosec);
  const clamp = (value, low, high) => Math.min(Math.max(value, low), high);
  const fixed = (value, digits) => (value === null ? "n/a" : value.toFixed(digits));   // null: NaN on the node

  // messages and errors ---------------------------------------------------------------

  let bannerTimer = null;
  function showError(text) {
    const banner = $("banner");
    banner.textContent = text;
    banner.hidden = false;
    clearTimeout(bannerTimer);
    bannerTimer = setTimeout(() => { banner.hidden = true; }, BANNER_MS);
    log(text, true);
  }

  function log(text, bad = false) {
    const item = document.createElement("li");
    item.textContent = `${new Date().toLocaleTimeString()} ${text}`;
    if (bad) item.className = "bad";
    $("log").prepend(item);
    while ($("log").children.length > 50) $("log").lastChild.remove();
  }

  function send(command) {
    if (!page.socket || page.socket.readyState !== WebSocket.OPEN) {
      showError(`not connected: ${command.type} was not sent`);
      return;
    }
    page.socket.send(JSON.stringify(command));
  }

  // frames ---------------------------------------------------------------------------

  function onFrame(buffer) {
    const headerLength = new DataView(buffer).getUint32(0);
    const header = JSON.parse(new TextDecoder().decode(new Uint8Array(buffer, 4, headerLength)));
    page.pending = {header, jpeg: new Blob([new Uint8Array(buffer, 4 + headerLength)], {type: "image/jpeg"})};
    drawPending();
  }

  async function drawPending() {
    if (page.decoding || page.drag || !page.pending) return;
    const {header, jpeg} = page.pending;
    page.pending = null;
    page.decoding = true;
    try {
      const bitmap = await createImageBitmap(jpeg);
      if (page.drag) {                    // a drag began while decoding: keep the frame it began on
        page.pending = page.pending || {header, jpeg};
        bitmap.close();
        return;
      }
      for (const canvas of [frameCanvas, overlay]) {
        if (canvas.width !== header.width || canvas.height !== header.height) {
          canvas.width = header.width;
          canvas.height = header.height;
        }
      }
      frameContext.drawImage(bitmap, 0, 0);
      bitmap.close();
      page.shown = {...header, key: stampKey(header.stamp)};
      $("frame-info").textContent = `frame ${page.shown.key} (${header.width}x${header.height}`
        + `${header.frame_id ? ", " + header.frame_id : ""})`;
      drawOverlay();
    } catch (error) {
      showError(`could not show a frame: ${error}`);
    } finally {
      page.decoding = false;
      drawPending();
    }
  }

  function trackForShownFrame() {
    const exact = page.tracks.get(page.shown.key);
    if (exact) return {track: exact, matched: true};
    let previous = null;       // the newest track of an older frame: drawn dashed until this frame's comes
    for (const track of page.tracks.values()) {
      if (stampBefore(track.stamp, page.shown.stamp) && (!previous || stampBefore(previous.stamp, track.stamp))) {
        previous = track;
      }
    }
    return {track: previous, matched: false};
  }

  // LOST while re-detection searches the whole frame shows as SEARCHING: the box is the last one seen.
  function shownState(track) {
    return track.state === "LOST" && track.searching ? "SEARCHING" : track.state;
  }

  function drawOverlay() {
    overlayContext.clearRect(0, 0, overlay.width, overlay.height);
    page.overlayBox = null;
    if (page.shown) {
      const {track, matched} = trackForShownFrame();
      page.overlayMatched = matched;
      if (track && track.track_id && track.state !== "IDLE") {
        const [x, y, w, h] = track.box;
        overlayContext.lineWidth = Math.max(2, overlay.width / 320);
        overlayContext.strokeStyle = BOX_COLORS[shownState(track)] || "#fff";
        overlayContext.setLineDash(matched ? [] : [8, 6]);
        overlayContext.strokeRect(x, y, w, h);
        overlayContext.font = `${Math.round(overlay.width / 40)}px system-ui, sans-serif`;
        overlayContext.fillStyle = overlayContext.strokeStyle;
        overlayContext.fillText(`${shownState(track)} ${fixed(track.confidence, 2)}`, x, Math.max(14, y - 6));
        page.overlayBox = matched ? track.box : null;
      }
    }
    if (page.drag) {
      const [x, y, w, h] = dragBox(page.drag);
      overlayContext.lineWidth = 2;
      overlayContext.strokeStyle = "#fff";
      overlayContext.setLineDash([6, 4]);
      overlayContext.strokeRect(x, y, w, h);
    }
  }

  // drag to initialise ---------------------------------------------------------------

  function toImage(event) {       // client (CSS) pixels -> pixels of the frame, whatever the page's scale
    const rect = overlay.getBoundingClientRect();
    return [clamp((event.clientX - rect.left) * overlay.width / rect.width, 0, overlay.width),
            clamp((event.clientY - rect.top) * overlay.height / rect.height, 0, overlay.height)];
  }

  function dragBox(drag) {
    const [x0, y0] = drag.start, [x1, y1] = drag.end;
    return [Math.min(x0, x1), Math.min(y0, y1), Math.abs(x1 - x0), Math.abs(y1 - y0)];
  }

  overlay.addEventListener("pointerdown", (event) => {
    if (event.button !== 0 || !page.shown) return;
    overlay.setPointerCapture(event.pointerId);
    const point = toImage(event);
    page.drag = {frame: page.shown, start: point, end: point, client: [event.clientX, event.clientY]};
    event.preventDefault();
  });
  overlay.addEventListener("pointermove", (event) => {
    if (!page.drag) return;
    page.drag.end = toImage(event);
    drawOverlay();
  });
  overlay.addEventListener("pointerup", (event) => {
    const drag = page.drag;
    if (!drag) return;
    drag.end = toImage(event);
    page.drag = null;
    const moved = Math.max(Math.abs(event.clientX - drag.client[0]), Math.abs(event.clientY - drag.client[1]));
    if (moved >= MIN_DRAG_CSS_PX) {
      page.lastInit = {stamp: drag.frame.stamp, box: dragBox(drag)};
      send({type: "init", ...page.lastInit});
    }
    drawOverlay();
    drawPending();
  });
  overlay.addEventListener("pointercancel", () => { page.drag = null; drawOverlay(); drawPending(); });

  $("stop").addEventListener("click", () => send({type: "stop"}));
  document.addEventListener("keydown", (event) => {
    if (event.key !== "Escape") return;
    page.drag = null;        // Esc also drops a drag in progress
    drawOverlay();
    drawPending();
    send({type: "stop"});
  });

  // events from the console ------------------------------------------------------------

  function onTrack(track) {
    track.key = stampKey(track.stamp);
    page.tracks.set(track.key, track);
    while (page.tracks.size > KEPT_TRACKS) page.tracks.delete(page.tracks.keys().next().value);
    if (!page.latestTrack || stampBefore(page.latestTrack.stamp, track.stamp)) {
      page.latestTrack = track;
      const state = $("state");
      state.textContent = shownState(track);
      state.className = `badge state-${shownState(track)}`;
      $("track").textContent = track.track_id ? `track ${track.track_id}` : "no track";
      $("score").textContent = track.track_id ?
        `confidence ${fixed(track.confidence, 3)}, score ${fixed(track.score, 3)}` : "";
    }
    if (track.track_id) {
      if (track.track_id !== page.seriesTrack) {
        page.series = [];
        page.seriesTrack = track.track_id;
      }
      const error = page.errors.get(track.key);
      page.series.push({key: track.key, score: track.score, cle: error ? error.cle : null});
      if (page.series.length > PLOT_FRAMES) page.series.shift();
      drawPlot();
    }
    if (page.shown) drawOverlay();
  }

  function onError(error) {
    const key = stampKey(error.stamp);
    page.errors.set(key, error);
    while (page.errors.size > KEPT_TRACKS) page.errors.delete(page.errors.keys().next().value);
    const point = page.series.find((p) => p.key === key);
    if (point) {
      point.cle = error.cle;
      drawPlot();
    }
  }

  function onDiagnostics(event) {
    $("diagnostics-message").textContent = `${event.level}: ${event.message}`;
    const table = $("diagnostics");
    table.replaceChildren();
    for (const [key, value] of Object.entries(event.values)) {
      const row = table.insertRow();
      row.insertCell().textContent = LABELS[key] || readable(key);
      row.insertCell().textContent = value;
    }
    const recording = event.values.recording;
    const badge = $("recording");
    const on = recording && recording !== "off" && !recording.startsWith("not");
    badge.textContent = on ? `REC ${recording}` : `recording: ${recording || "?"}`;
    badge.className = on ? "badge rec" : "badge";
  }

  function onStatus(event) {
    $("node").textContent = event.node_present
      ? `${event.node} · ${event.image_topic || "no image topic yet"}`
      : `waiting for ${event.node}`;
    if (event.node_present && !event.initialize_ready) $("node").textContent += " (initialize not ready)";
  }

  function onResult(event) {
    const mine = event.viewer === page.viewer;
    if (mine) page.lastResult = event;
    const who = mine ? "you" : `viewer ${event.viewer}`;
    const text = `${who}: ${event.command} ${event.ok ? "ok" : "failed"}: ${event.message}`;
    if (!event.ok && mine) showError(text);
    else log(text);
  }

  const handlers = {
    hello: (event) => { page.viewer = event.viewer; $("policy").textContent = `Steering: ${event.policy}.`; },
    status: onStatus,
    config: (event) => { page.cleThreshold = event.cle_threshold; drawPlot(); },
    track: onTrack,
    error: onError,
    diagnostics: onDiagnostics,
    result: onResult,
    refused: (event) => { page.refusals.push(event.reason); showError(`refused: ${event.reason}`); },
    image_error: (event) => { $("frame-info").textContent = `image error: ${event.message}`; },
  };

  // plot: score (left axis) and CLE with its threshold (right axis), as in the paper's Fig. 6 ---------

  function drawPlot() {
    const context = plot.getContext("2d");
    const {width, height} = plot;
    const left = 40, right = 44, top = 12, bottom = 22;
    const plotWidth = width - left - right, plotHeight = height - top - bottom;
    context.clearRect(0, 0, width, height);
    context.font = "11px system-ui, sans-serif";
    const series = page.series, threshold = page.cleThreshold;
    const cles = series.map((p) => p.cle).filter((c) => c !== null);
    const cleMax = Math.max(2 * threshold, ...cles.map((c) => 1.1 * c));
    const span = clamp(series.length, 60, PLOT_FRAMES);   // frames across the plot: it fills as the track goes on
    const x = (i) => left + (i / (span - 1)) * plotWidth;
    const yScore = (s) => top + (1 - s) * plotHeight;
    const yCle = (c) => top + (1 - Math.min(c, cleMax) / cleMax) * plotHeight;

    series.forEach((p, i) => {    // frames within the threshold shaded
      if (p.cle !== null && p.cle <= threshold) {
        context.fillStyle = "#2fbf4f22";
        context.fillRect(x(i) - plotWidth / span / 2, top, plotWidth / span + 1, plotHeight);
      }
    });
    context.strokeStyle = "#2a333b";
    context.setLineDash([]);
    context.strokeRect(left, top, plotWidth, plotHeight);
    context.fillStyle = "#4da3ff";            // score axis, left
    context.textAlign = "right";
    for (const tick of [0, 0.5, 1]) context.fillText(tick.toFixed(1), left - 4, yScore(tick) + 4);
    context.fillStyle = "#ffd166";            // CLE axis, right
    context.textAlign = "left";
    context.fillText(`${Math.round(cleMax)} px`, width - right + 4, top + 8);
    context.fillText("0 px", width - right + 4, top + plotHeight);
    context.fillStyle = "#8a96a0";
    context.fillText(`track ${page.seriesTrack || "-"}, last ${series.length} frames`, left, height - 6);

    context.strokeStyle = "#e5484d";
    context.setLineDash([5, 4]);
    context.beginPath();
    context.moveTo(left, yCle(threshold));
    context.lineTo(left + plotWidth, yCle(threshold));
    context.stroke();
    context.fillStyle = "#e5484d";
    context.fillText(`${threshold} px`, width - right + 4, yCle(threshold) + 4);
    context.setLineDash([]);

    const line = (color, value, scale) => {
      context.strokeStyle = color;
      context.lineWidth = 1.5;
      context.beginPath();
      let drawing = false;
      series.forEach((p, i) => {
        const v = value(p);
        if (v === null) { drawing = false; return; }
        if (drawing) context.lineTo(x(i), scale(v)); else context.moveTo(x(i), scale(v));
        drawing = true;
      });
      context.stroke();
    };
    line("#4da3ff", (p) => p.score, yScore);
    if (cles.length) line("#ffd166", (p) => p.cle, yCle);
    context.fillStyle = "#4da3ff";
    context.fillText("score", left + 6, top + 12);
    if (cles.length) {
      context.fillStyle = "#ffd166";
      context.fillText("CLE", left + 44, top + 12);
    } else {
      context.fillStyle = "#8a96a0";
      context.fillText("CLE: no ground truth", left + 44, top + 12);
    }
  }

  // connection -------------------------------------------------------------------------

  function setConnection(text, good) {
    const badge = $("connection");
    badge.textContent = text;
    badge.className = `badge ${good ? "ok" : "bad"}`;
  }

  function connect() {
    const socket = new WebSocket(socketUrl);
    socket.binaryType = "arraybuffer";
    page.socket = socket;
    socket.onopen = () => setConnection("connected", true);
    socket.onmessage = (message) => {
      if (typeof message.data !== "string") { onFrame(message.data); return; }
      try {
        const event = JSON.parse(message.data);
        (handlers[event.type] || (() => {}))(event);
      } catch (error) {
        showError(`could not handle a message from the console: ${error}`);
      }
    };
    socket.onclose = (event) => {
      setConnection(`disconnected (${event.code}); retrying`, false);
      setTimeout(connect, RECONNECT_MS);
    };
  }

  drawPlot();
  connect();
})();
