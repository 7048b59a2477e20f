/* refm viewer: plays a source skeleton and results on their meshes side by side on one clock.
 *
 * Needs the global THREE (the vendored three.js bundle). A panel spec is what evaluation/view/panels.py
 * writes: {label, kind: "skeleton"|"mesh", fps, frames, glb (base64), and for a measured result hits
 * ({all, strict}, each {offsets, vertices}: base64 int32), pen_limb and pen_strict (per frame), metrics, note}.
 * One WebGL canvas draws every panel in its own viewport with one camera (orbit with the mouse).
 */
(function () {
  'use strict';

  const BASE_COLOUR = [0.74, 0.76, 0.8];
  const HIT_COLOUR = [0.97, 0.62, 0.3]; // a standard Pen hit
  const STRICT_COLOUR = [0.85, 0.05, 0.05]; // a strict Pen hit
  const PLOT_COLOURS = ['#d62728', '#1f77b4', '#2ca02c', '#9467bd', '#ff7f0e', '#8c564b', '#e377c2', '#17becf'];

  function bytesOf(b64) {
    const text = atob(b64);
    const out = new Uint8Array(text.length);
    for (let i = 0; i < text.length; i++) out[i] = text.charCodeAt(i);
    return out;
  }

  function int32Of(b64) {
    const bytes = bytesOf(b64);
    return new Int32Array(bytes.buffer, 0, bytes.byteLength >> 2);
  }

  function parseGlb(b64) {
    return new Promise((resolve, reject) => {
      new THREE.GLTFLoader().parse(bytesOf(b64).buffer, '', resolve, reject);
    });
  }

  function formatMetric(key, value) {
    if (value === null || value === undefined) return '–';
    if (key.startsWith('pen') || key.startsWith('rest_pen')) return (100 * value).toFixed(2) + ' %';
    return value.toFixed(key === 'sem_sim' ? 4 : 3);
  }

  /* One panel: its scene, the animated glTF, and the per-frame hit colouring or skeleton joints. */
  class Panel {
    constructor(spec, gltf, highlight) {
      this.spec = spec;
      this.frames = spec.frames;
      this.fps = spec.fps;
      this.frame = -1;
      this.scene = new THREE.Scene();
      this.scene.background = new THREE.Color(0xf3f4f6);
      this.scene.add(new THREE.HemisphereLight(0xffffff, 0x8a8a8a, 2.2));
      const sun = new THREE.DirectionalLight(0xffffff, 1.6);
      sun.position.set(2, 5, 4);
      this.scene.add(sun);
      this.scene.add(new THREE.GridHelper(20, 40, 0x9aa0a6, 0xd0d4d8));
      this.root = gltf.scene;
      this.scene.add(this.root);
      this.mixer = new THREE.AnimationMixer(this.root);
      this.action = null;
      if (gltf.animations.length) {
        this.action = this.mixer.clipAction(gltf.animations[0]);
        this.action.setLoop(THREE.LoopOnce, 1);
        this.action.clampWhenFinished = true;
        this.action.play();
      }
      this.bones = [];
      this.meshes = [];
      this.root.traverse((o) => {
        if (o.isBone) this.bones.push(o);
        if (o.isSkinnedMesh) this.meshes.push(o);
      });
      this.hits = null;
      this.lit = [];
      if (spec.kind === 'mesh') this.dressMesh(highlight ? spec.hits : null);
      else this.addSkeleton();
      this.setFrame(0);
      this.home = this.rootPosition();
    }

    dressMesh(hits) {
      for (const mesh of this.meshes) {
        mesh.frustumCulled = false;
        const n = mesh.geometry.attributes.position.count;
        const colours = new Float32Array(3 * n);
        for (let i = 0; i < n; i++) colours.set(BASE_COLOUR, 3 * i);
        mesh.geometry.setAttribute('color', new THREE.BufferAttribute(colours, 3));
        mesh.material = new THREE.MeshStandardMaterial({ vertexColors: true, roughness: 0.75, metalness: 0.0 });
      }
      const lists = (h) => ({ offsets: int32Of(h.offsets), vertices: int32Of(h.vertices) });
      if (hits && this.meshes.length) this.hits = { all: lists(hits.all), strict: lists(hits.strict) };
    }

    addSkeleton() {
      this.scene.add(new THREE.SkeletonHelper(this.root));
      const ball = new THREE.SphereGeometry(0.018, 10, 8);
      const material = new THREE.MeshStandardMaterial({ color: 0x2b6cb0, roughness: 0.6 });
      this.joints = new THREE.InstancedMesh(ball, material, Math.max(1, this.bones.length));
      this.joints.frustumCulled = false;
      this.scene.add(this.joints);
    }

    rootPosition() {
      const p = new THREE.Vector3();
      if (this.bones.length) this.bones[0].getWorldPosition(p);
      return p;
    }

    /* Pose frame f (clamped): the glTF animation sampled at its key time, then the hit colours. */
    setFrame(f) {
      f = Math.max(0, Math.min(this.frames - 1, f));
      if (f === this.frame) return;
      this.frame = f;
      if (this.action) {
        this.action.time = f / this.fps;
        this.mixer.update(0);
      }
      this.root.updateMatrixWorld(true);
      if (this.hits) this.colourHits(f);
      if (this.joints) {
        const m = new THREE.Matrix4();
        const p = new THREE.Vector3();
        this.bones.forEach((bone, i) => {
          bone.getWorldPosition(p);
          this.joints.setMatrixAt(i, m.makeTranslation(p.x, p.y, p.z));
        });
        this.joints.instanceMatrix.needsUpdate = true;
      }
    }

    colourHits(f) {
      const attr = this.meshes[0].geometry.attributes.color;
      const colours = attr.array;
      for (const list of this.lit) for (const v of list) colours.set(BASE_COLOUR, 3 * v);
      const at = (h) => h.vertices.subarray(h.offsets[f], h.offsets[f + 1]);
      this.lit = [at(this.hits.all), at(this.hits.strict)];
      for (const v of this.lit[0]) colours.set(HIT_COLOUR, 3 * v);
      for (const v of this.lit[1]) colours.set(STRICT_COLOUR, 3 * v);
      attr.needsUpdate = true;
    }

    dispose() {
      this.scene.traverse((o) => {
        if (o.geometry) o.geometry.dispose();
        if (o.material) [].concat(o.material).forEach((m) => m.dispose());
      });
    }
  }

  /* The page's player: panels, one clock, transport controls, captions and the Pen-over-time plot.
   * elements: {canvas, captions, play, scrub, counter, speed, loop, follow, and optional plot (a 2D canvas) and
   * plotMetric (a select of pen_limb or pen_strict)};
   * options: {highlight: colour hits, metrics: show metric tables, plot: draw the Pen plot}. */
  class Player {
    constructor(elements, options) {
      this.el = elements;
      this.options = Object.assign({ highlight: true, metrics: true, plot: true }, options || {});
      this.renderer = new THREE.WebGLRenderer({ canvas: elements.canvas, antialias: true });
      this.renderer.setPixelRatio(window.devicePixelRatio || 1);
      this.camera = new THREE.PerspectiveCamera(40, 1, 0.05, 200);
      this.controls = new THREE.OrbitControls(this.camera, elements.canvas);
      this.panels = [];
      this.time = 0;
      this.duration = 0;
      this.clockFps = 30;
      this.playing = false;
      this.last = null;
      elements.play.addEventListener('click', () => (this.playing ? this.pause() : this.play()));
      elements.scrub.addEventListener('input', () => this.seekFrame(Number(elements.scrub.value)));
      if (elements.plot) elements.plot.addEventListener('click', (e) => {
        const box = elements.plot.getBoundingClientRect();
        this.seek(((e.clientX - box.left) / box.width) * this.duration);
      });
      if (elements.plotMetric) elements.plotMetric.addEventListener('change', () => this.drawPlot());
      requestAnimationFrame((now) => this.tick(now));
    }

    get frame() {
      return Math.round(this.time * this.clockFps);
    }

    get frameCount() {
      return Math.round(this.duration * this.clockFps) + 1;
    }

    /* Show a list of panel specs (replacing the current ones); resolves once every GLB is parsed. */
    async show(specs) {
      this.pause();
      const gltfs = await Promise.all(specs.map((s) => parseGlb(s.glb)));
      this.panels.forEach((p) => p.dispose());
      this.panels = specs.map((s, i) => new Panel(s, gltfs[i], this.options.highlight));
      this.clockFps = Math.max(...specs.map((s) => s.fps));
      this.duration = Math.max(...specs.map((s) => (s.frames - 1) / s.fps));
      this.el.scrub.max = String(this.frameCount - 1);
      this.fitCamera();
      this.writeCaptions();
      this.seek(0);
    }

    fitCamera() {
      const first = this.panels.find((p) => p.spec.kind === 'mesh') || this.panels[0];
      const box = new THREE.Box3().setFromObject(first.root);
      const size = box.getSize(new THREE.Vector3());
      const centre = box.getCenter(new THREE.Vector3());
      const height = Math.max(size.y, 0.5);
      this.controls.target.set(centre.x, centre.y, centre.z);
      this.camera.position.set(centre.x + 0.35 * height, centre.y + 0.15 * height, centre.z + 2.1 * height);
      this.controls.update();
    }

    writeCaptions() {
      const box = this.el.captions;
      box.replaceChildren();
      let measured = 0;
      for (const panel of this.panels) {
        const div = document.createElement('div');
        div.className = 'caption';
        const title = document.createElement('div');
        title.className = 'caption-title';
        if (panel.spec.pen_limb && this.options.plot) {
          const swatch = document.createElement('span');
          swatch.className = 'swatch';
          swatch.style.background = PLOT_COLOURS[measured++ % PLOT_COLOURS.length];
          title.appendChild(swatch);
        }
        title.appendChild(document.createTextNode(panel.spec.label));
        div.appendChild(title);
        if (this.options.metrics && panel.spec.metrics) div.appendChild(this.metricTable(panel.spec.metrics));
        if (this.options.metrics && panel.spec.note) {
          const note = document.createElement('div');
          note.className = 'note';
          note.textContent = panel.spec.note;
          div.appendChild(note);
        }
        box.appendChild(div);
      }
    }

    metricTable(metrics) {
      const rows = [['limb Pen', 'pen_limb', 'rest_pen_limb'], ['strict Pen', 'pen_strict', 'rest_pen_strict'],
        ['Curv (m/s²)', 'curv'], ['Sem_sim', 'sem_sim'], ['foot skate (m/s)', 'foot_skate']];
      const table = document.createElement('table');
      table.className = 'metrics';
      for (const [name, key, rest] of rows) {
        const tr = table.insertRow();
        tr.insertCell().textContent = name;
        const value = tr.insertCell();
        value.textContent = formatMetric(key, metrics[key]);
        value.dataset.metric = key;
        if (rest) tr.insertCell().textContent = 'rest ' + formatMetric(rest, metrics[rest]);
      }
      return table;
    }

    play() {
      if (this.time >= this.duration) this.seek(0);
      this.playing = true;
      this.el.play.textContent = 'Pause';
    }

    pause() {
      this.playing = false;
      this.el.play.textContent = 'Play';
    }

    seekFrame(f) {
      this.seek(f / this.clockFps);
    }

    seek(t) {
      this.time = Math.max(0, Math.min(this.duration, t));
      for (const p of this.panels) p.setFrame(Math.round(this.time * p.fps));
      this.el.scrub.value = String(this.frame);
      this.el.counter.textContent = `frame ${this.frame} / ${this.frameCount - 1}`;
      this.el.counter.dataset.frame = String(this.frame);
      this.drawPlot();
    }

    tick(now) {
      const dt = this.last === null ? 0 : (now - this.last) / 1000;
      this.last = now;
      if (this.playing && this.panels.length) {
        let t = this.time + dt * Number(this.el.speed.value);
        if (t > this.duration) {
          if (this.el.loop.checked && this.duration > 0) t %= this.duration;
          else {
            t = this.duration;
            this.pause();
          }
        }
        this.seek(t);
      }
      this.render();
      requestAnimationFrame((next) => this.tick(next));
    }

    render() {
      const canvas = this.el.canvas;
      const w = canvas.clientWidth;
      const h = canvas.clientHeight;
      if (!this.panels.length || w === 0 || h === 0) return;
      const size = this.renderer.getSize(new THREE.Vector2());
      if (size.x !== w || size.y !== h) this.renderer.setSize(w, h, false);
      this.renderer.setScissorTest(true);
      const n = this.panels.length;
      const shift = new THREE.Vector3();
      this.panels.forEach((panel, i) => {
        const x = Math.round((i * w) / n);
        const width = Math.round(((i + 1) * w) / n) - x;
        this.renderer.setViewport(x, 0, width, h);
        this.renderer.setScissor(x, 0, width, h);
        this.camera.aspect = width / h;
        this.camera.updateProjectionMatrix();
        shift.set(0, 0, 0);
        if (this.el.follow && this.el.follow.checked) {
          shift.subVectors(panel.rootPosition(), panel.home);
          shift.y = 0;
        }
        this.camera.position.add(shift);
        this.renderer.render(panel.scene, this.camera);
        this.camera.position.sub(shift);
      });
    }

    drawPlot() {
      const canvas = this.el.plot;
      if (!canvas || !this.options.plot) return;
      const measured = this.panels.filter((p) => p.spec.pen_limb);
      canvas.hidden = measured.length === 0;
      if (!measured.length) return;
      const ratio = window.devicePixelRatio || 1;
      const w = Math.max(1, Math.round(canvas.clientWidth * ratio));
      const h = Math.max(1, Math.round(canvas.clientHeight * ratio));
      if (canvas.width !== w || canvas.height !== h) {
        canvas.width = w;
        canvas.height = h;
      }
      const g = canvas.getContext('2d');
      g.clearRect(0, 0, w, h);
      const key = this.el.plotMetric ? this.el.plotMetric.value : 'pen_limb';
      const name = key === 'pen_strict' ? 'strict Pen' : 'limb Pen';
      const top = Math.max(1e-4, ...measured.map((p) => Math.max(...p.spec[key])));
      const pad = 18 * ratio;
      const x = (t) => (this.duration > 0 ? (t / this.duration) * w : 0);
      const y = (v) => h - pad - (v / top) * (h - 2 * pad);
      g.lineWidth = 1.5 * ratio;
      measured.forEach((panel, k) => {
        g.strokeStyle = PLOT_COLOURS[k % PLOT_COLOURS.length];
        g.beginPath();
        panel.spec[key].forEach((v, f) => (f ? g.lineTo : g.moveTo).call(g, x(f / panel.fps), y(v)));
        g.stroke();
      });
      g.fillStyle = '#555';
      g.font = `${11 * ratio}px sans-serif`;
      g.fillText(`${name} per frame (top of the plot ${(100 * top).toFixed(2)} %)`, 4 * ratio, 12 * ratio);
      g.strokeStyle = '#111';
      g.lineWidth = ratio;
      g.beginPath();
      g.moveTo(x(this.time), 0);
      g.lineTo(x(this.time), h);
      g.stroke();
    }
  }

  window.RefmPlayer = Player;
})();
