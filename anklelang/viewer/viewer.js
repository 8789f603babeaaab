// anklelang model viewer: a dependency-free Canvas-2D renderer (painter's algorithm),
// so the page works offline and in any headless browser without WebGL.
(function () {
  "use strict";
  const D = JSON.parse(document.getElementById("ankle-data").textContent);
  const canvas = document.getElementById("view");
  const ctx = canvas.getContext("2d");
  const status = document.getElementById("status");
  const state = { yaw: -0.6, pitch: 0.35, zoom: 1.0, step: 0, pan: [0, 0],
                  groups: {}, showCart: true, showSites: true, showFrames: true };
  D.groups.forEach(g => state.groups[g] = true);

  // ---- math -----------------------------------------------------------------
  function rotZYX(y, p, r) {  // intrinsic Z-Y-X = Rz(y) Ry(p) Rx(r), radians
    const cy = Math.cos(y), sy = Math.sin(y), cp = Math.cos(p), sp = Math.sin(p),
          cr = Math.cos(r), sr = Math.sin(r);
    return [[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr]];
  }
  function mv(M, v) { return [M[0][0] * v[0] + M[0][1] * v[1] + M[0][2] * v[2],
                              M[1][0] * v[0] + M[1][1] * v[1] + M[1][2] * v[2],
                              M[2][0] * v[0] + M[2][1] * v[1] + M[2][2] * v[2]]; }
  // pose of a bone at the current step: x_now = R (x - o) + o + d
  function poseOf(bone) {
    const s = D.steps.length ? D.steps[state.step] : null;
    const k = s && s.bones[bone];
    if (!k) return null;
    return { R: rotZYX(k[0], k[1], k[2]), d: [k[3], k[4], k[5]], o: D.origins[bone] };
  }
  function place(pose, x) {
    if (!pose) return x;
    const r = mv(pose.R, [x[0] - pose.o[0], x[1] - pose.o[1], x[2] - pose.o[2]]);
    return [r[0] + pose.o[0] + pose.d[0], r[1] + pose.o[1] + pose.d[1], r[2] + pose.o[2] + pose.d[2]];
  }
  // camera: world is the tibia frame (+Z distal); show +Z down the screen
  function camera() {
    const cy = Math.cos(state.yaw), sy = Math.sin(state.yaw),
          cp = Math.cos(state.pitch), sp = Math.sin(state.pitch);
    return function (x) {
      const c = D.center, px = x[0] - c[0], py = x[1] - c[1], pz = x[2] - c[2];
      const u = cy * px - sy * py, w = sy * px + cy * py;   // orbit about Z
      const v = cp * pz - sp * w, depth = sp * pz + cp * w;  // tilt
      const s = state.zoom * Math.min(canvas.width, canvas.height) / D.extent;
      return [canvas.width / 2 + state.pan[0] + s * u, canvas.height / 2 + state.pan[1] + s * v, depth];
    };
  }
  function forceColor(f, fmax) {
    const t = Math.max(0, Math.min(1, fmax > 0 ? f / fmax : 0));
    const r = Math.round(60 + 195 * t), g = Math.round(120 * (1 - t) + 40), b = Math.round(220 * (1 - t));
    return "rgb(" + r + "," + g + "," + b + ")";
  }
  function thicknessColor(t, tmax) {
    const u = Math.max(0, Math.min(1, t / (tmax || 1)));
    return "rgba(" + Math.round(40 + 200 * u) + "," + Math.round(160 + 60 * (1 - u)) + ",80,0.9)";
  }

  // ---- draw -------------------------------------------------------------------
  function draw() {
    const proj = camera();
    ctx.fillStyle = "#ffffff";
    ctx.fillRect(0, 0, canvas.width, canvas.height);
    const light = [0.3, -0.5, -0.8];
    const tris = [];
    D.bones.forEach(b => {
      const pose = poseOf(b.name);
      const P = b.vertices.map(v => place(pose, v));
      const S = P.map(proj);
      for (let i = 0; i < b.faces.length; i++) {
        const f = b.faces[i], a = P[f[0]], bb = P[f[1]], c = P[f[2]];
        const e1 = [bb[0] - a[0], bb[1] - a[1], bb[2] - a[2]], e2 = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
        const n = [e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]];
        const nl = Math.hypot(n[0], n[1], n[2]) || 1;
        const lam = Math.abs((n[0] * light[0] + n[1] * light[1] + n[2] * light[2]) / nl);
        const sa = S[f[0]], sb = S[f[1]], sc = S[f[2]];
        tris.push([(sa[2] + sb[2] + sc[2]) / 3, sa, sb, sc, b.color, 0.35 + 0.65 * lam]);
      }
    });
    tris.sort((p, q) => q[0] - p[0]);
    for (const t of tris) {
      const c = t[4], k = t[5];
      ctx.fillStyle = "rgb(" + Math.round(c[0] * k) + "," + Math.round(c[1] * k) + "," + Math.round(c[2] * k) + ")";
      ctx.beginPath(); ctx.moveTo(t[1][0], t[1][1]); ctx.lineTo(t[2][0], t[2][1]); ctx.lineTo(t[3][0], t[3][1]);
      ctx.closePath(); ctx.fill();
    }
    // cartilage layers (points coloured by thickness)
    if (state.showCart) D.cartilage.forEach(L => {
      const pose = poseOf(L.bone);
      L.points.forEach((p, i) => {
        const s = proj(place(pose, p));
        ctx.fillStyle = thicknessColor(L.thickness[i], D.tmax);
        ctx.fillRect(s[0] - 1, s[1] - 1, 2.5, 2.5);
      });
    });
    // fibers, coloured by force (computed from the current poses with the bilinear law)
    let fmax = 0;
    const segs = [];
    D.fibers.forEach(F => {
      if (!state.groups[F.group]) return;
      const po = poseOf(F.origin_bone), pi = poseOf(F.insertion_bone);
      F.origin.forEach((a, j) => {
        const A = place(po, a), B = place(pi, F.insertion[j]);
        const L = Math.hypot(A[0] - B[0], A[1] - B[1], A[2] - B[2]);
        const f = F.k * Math.max(0, L - F.rest[j] - F.toe);
        fmax = Math.max(fmax, f);
        segs.push([proj(A), proj(B), f]);
      });
    });
    ctx.lineWidth = 1.4;
    segs.forEach(s => { ctx.strokeStyle = D.steps.length ? forceColor(s[2], fmax) : "#c0392b";
      ctx.beginPath(); ctx.moveTo(s[0][0], s[0][1]); ctx.lineTo(s[1][0], s[1][1]); ctx.stroke(); });
    // insertion sites with their widths
    if (state.showSites) D.sites.forEach(S => {
      const pose = poseOf(S.bone);
      const a = proj(place(pose, S.a)), b = proj(place(pose, S.b));
      ctx.strokeStyle = "#111"; ctx.lineWidth = 3;
      ctx.beginPath(); ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]); ctx.stroke();
    });
    // bone frames
    if (state.showFrames) D.frames.forEach(F => {
      const pose = poseOf(F.bone);
      const o = place(pose, F.origin);
      const so = proj(o);
      ["#d62728", "#2ca02c", "#1f77b4"].forEach((col, i) => {
        const tip = place(pose, [F.origin[0] + 10 * F.axes[i][0], F.origin[1] + 10 * F.axes[i][1], F.origin[2] + 10 * F.axes[i][2]]);
        const st = proj(tip);
        ctx.strokeStyle = col; ctx.lineWidth = 2;
        ctx.beginPath(); ctx.moveTo(so[0], so[1]); ctx.lineTo(st[0], st[1]); ctx.stroke();
      });
    });
    const label = document.getElementById("steplabel");
    if (label) label.textContent = D.steps.length ?
      ("step " + state.step + " / " + (D.steps.length - 1) + "  input " + D.steps[state.step].input.toFixed(1) + "°  max fiber force " + fmax.toFixed(1) + " N") : "neutral pose";
  }

  // ---- UI ----------------------------------------------------------------------
  const controls = document.getElementById("controls");
  D.groups.forEach(g => {
    const l = document.createElement("label");
    const c = document.createElement("input"); c.type = "checkbox"; c.checked = true;
    c.addEventListener("change", () => { state.groups[g] = c.checked; draw(); });
    l.appendChild(c); l.appendChild(document.createTextNode(" " + g + " ")); controls.appendChild(l);
  });
  [["cartilage", "showCart"], ["sites", "showSites"], ["frames", "showFrames"]].forEach(([name, key]) => {
    const l = document.createElement("label");
    const c = document.createElement("input"); c.type = "checkbox"; c.checked = true;
    c.addEventListener("change", () => { state[key] = c.checked; draw(); });
    l.appendChild(c); l.appendChild(document.createTextNode(" " + name + " ")); controls.appendChild(l);
  });
  const slider = document.getElementById("step");
  slider.max = Math.max(0, D.steps.length - 1);
  slider.addEventListener("input", () => { state.step = +slider.value; draw(); });
  let timer = null;
  document.getElementById("play").addEventListener("click", () => {
    if (timer) { clearInterval(timer); timer = null; return; }
    timer = setInterval(() => { state.step = (state.step + 1) % Math.max(1, D.steps.length);
      slider.value = state.step; draw(); }, 120);
  });
  let drag = null;
  canvas.addEventListener("mousedown", e => drag = [e.clientX, e.clientY, e.shiftKey]);
  window.addEventListener("mouseup", () => drag = null);
  window.addEventListener("mousemove", e => {
    if (!drag) return;
    const dx = e.clientX - drag[0], dy = e.clientY - drag[1];
    if (drag[2]) { state.pan[0] += dx; state.pan[1] += dy; }
    else { state.yaw += dx * 0.01; state.pitch += dy * 0.01; }
    drag = [e.clientX, e.clientY, drag[2]]; draw();
  });
  canvas.addEventListener("wheel", e => { e.preventDefault(); state.zoom *= Math.exp(-e.deltaY * 0.001); draw(); });

  if (D.steps.length) { state.step = D.steps.length - 1; slider.value = state.step; }
  draw();
  // self-check for tests: count non-white pixels of the rendered canvas
  const img = ctx.getImageData(0, 0, canvas.width, canvas.height).data;
  let ink = 0;
  for (let i = 0; i < img.length; i += 16) if (img[i] < 250 || img[i + 1] < 250 || img[i + 2] < 250) ink++;
  status.textContent = "rendered ink=" + ink;
  status.dataset.ink = ink;
})();
