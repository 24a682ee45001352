// The 3D view: source and target points (decimated Float32Array x, y, z rows), before or after
// the answer's transform, coloured by cloud or by height, with optional correspondence lines.
// It renders on demand (after a change or an orbit/zoom), not in a loop, so an idle page costs
// no CPU.
import * as THREE from "three";
import { OrbitControls } from "three/addons/OrbitControls.js";

const CLOUD_COLOURS = { source: new THREE.Color(0xf28e2b), target: new THREE.Color(0x4e79a7) };
const INLIER_COLOUR = new THREE.Color(0x59a14f);
const OUTLIER_COLOUR = new THREE.Color(0xe15759);
// A viridis-like ramp, low to high.
const HEIGHT_RAMP = [0x440154, 0x3b528b, 0x21918c, 0x5ec962, 0xfde725].map((c) => new THREE.Color(c));
const POINT_SIZE_PX = 2;
const INLIER_POINT_SIZE_PX = 4;
const OUTLIER_OPACITY = 0.3;
// Height colours and the camera's framing ignore the extreme 2 % (a few far or tall returns).
const LOW_QUANTILE = 0.02;
const HIGH_QUANTILE = 0.98;

// (4, 4) row-major nested array applied to Float32Array rows.
export function transformRows(xyz, transform) {
  const m = transform;
  const out = new Float32Array(xyz.length);
  for (let i = 0; i < xyz.length; i += 3) {
    const x = xyz[i], y = xyz[i + 1], z = xyz[i + 2];
    out[i] = m[0][0] * x + m[0][1] * y + m[0][2] * z + m[0][3];
    out[i + 1] = m[1][0] * x + m[1][1] * y + m[1][2] * z + m[1][3];
    out[i + 2] = m[2][0] * x + m[2][1] * y + m[2][2] * z + m[2][3];
  }
  return out;
}

function quantiles(values, low, high) {
  const sorted = Float32Array.from(values).sort();
  const at = (q) => sorted[Math.min(sorted.length - 1, Math.floor(q * sorted.length))];
  return [at(low), at(high)];
}

function column(xyz, axis) {
  const out = new Float32Array(xyz.length / 3);
  for (let i = 0; i < out.length; i++) out[i] = xyz[3 * i + axis];
  return out;
}

function rampColour(t, target) {
  const scaled = Math.min(Math.max(t, 0), 1) * (HEIGHT_RAMP.length - 1);
  const i = Math.min(Math.floor(scaled), HEIGHT_RAMP.length - 2);
  return target.copy(HEIGHT_RAMP[i]).lerp(HEIGHT_RAMP[i + 1], scaled - i);
}

export class RegistrationView {
  constructor(holder) {
    this.holder = holder;
    // preserveDrawingBuffer: screenshots and canvas reads show what was last drawn.
    this.renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(window.devicePixelRatio);
    holder.appendChild(this.renderer.domElement);
    this.scene = new THREE.Scene();
    this.scene.background = new THREE.Color(0x111111);
    this.camera = new THREE.PerspectiveCamera(50, 1, 0.1, 5000);
    this.camera.up.set(0, 0, 1); // LiDAR frames are z-up
    this.controls = new OrbitControls(this.camera, this.renderer.domElement);
    this.controls.addEventListener("change", () => this.render());
    this.clouds = { source: null, target: null }; // Float32Array rows in their own frames
    this.transform = null;
    this.correspondences = null; // [[xs, ys, zs, xt, yt, zt], ...]
    this.inlierRadius = 0.6;
    this.after = false;
    this.colourBy = "cloud";
    this.showCorrespondences = false;
    this.objects = [];
    this.framed = false;
    new ResizeObserver(() => this.resize()).observe(holder);
    this.resize();
  }

  resize() {
    const width = this.holder.clientWidth, height = this.holder.clientHeight;
    if (!width || !height) return;
    this.renderer.setSize(width, height);
    this.camera.aspect = width / height;
    this.camera.updateProjectionMatrix();
    this.render();
  }

  setCloud(part, xyz) {
    this.clouds[part] = xyz;
    if (part === "target" || !this.clouds.target) this.framed = false;
    this.rebuild();
  }

  setAnswer(transform, correspondences, inlierRadius) {
    this.transform = transform;
    this.correspondences = correspondences;
    this.inlierRadius = inlierRadius;
    this.rebuild();
  }

  setOptions({ after, colourBy, showCorrespondences }) {
    this.after = after;
    this.colourBy = colourBy;
    this.showCorrespondences = showCorrespondences;
    this.rebuild();
  }

  // Positions as shown: the source moved by the transform in the "after" view.
  shownPositions() {
    const shown = {};
    for (const [part, xyz] of Object.entries(this.clouds)) {
      if (!xyz) continue;
      const moved = part === "source" && this.after && this.transform;
      shown[part] = moved ? transformRows(xyz, this.transform) : xyz;
    }
    return shown;
  }

  rebuild() {
    for (const object of this.objects) {
      this.scene.remove(object);
      object.geometry.dispose();
      object.material.dispose();
    }
    this.objects = [];
    const shown = this.shownPositions();
    const parts = Object.keys(shown);
    if (!parts.length) {
      this.render();
      return;
    }
    const heights = parts.map((part) => column(shown[part], 2));
    const [low, high] = quantiles(Float32Array.from(heights.flatMap((h) => Array.from(h))),
      LOW_QUANTILE, HIGH_QUANTILE);
    parts.forEach((part, k) => this.addPoints(shown[part], heights[k], CLOUD_COLOURS[part], low, high));
    if (this.showCorrespondences && this.correspondences) this.addCorrespondences();
    if (!this.framed) this.frame(shown.target || shown.source);
    this.render();
  }

  addPoints(xyz, heights, cloudColour, low, high) {
    const colours = new Float32Array(xyz.length);
    const colour = new THREE.Color();
    const span = Math.max(high - low, 1e-6);
    for (let i = 0; i < heights.length; i++) {
      if (this.colourBy === "height") rampColour((heights[i] - low) / span, colour);
      else colour.copy(cloudColour);
      colours[3 * i] = colour.r;
      colours[3 * i + 1] = colour.g;
      colours[3 * i + 2] = colour.b;
    }
    const geometry = new THREE.BufferGeometry();
    geometry.setAttribute("position", new THREE.BufferAttribute(xyz, 3));
    geometry.setAttribute("color", new THREE.BufferAttribute(colours, 3));
    const material = new THREE.PointsMaterial({
      size: POINT_SIZE_PX, sizeAttenuation: false, vertexColors: true,
    });
    const points = new THREE.Points(geometry, material);
    this.scene.add(points);
    this.objects.push(points);
  }

  // Lines from each source point (moved in the "after" view) to its target point. A pair is an
  // inlier when the answer's transform brings them within the inlier radius: in the "after" view
  // its line is shorter than that, so its target point is marked too. Outliers are drawn faint.
  addCorrespondences() {
    const rows = this.correspondences;
    const moved = transformRows(Float32Array.from(rows.flatMap((r) => r.slice(0, 3))), this.transform);
    const lines = { inlier: [], outlier: [] };
    const inlierTargets = [];
    rows.forEach((row, i) => {
      const source = moved.subarray(3 * i, 3 * i + 3);
      const residual = Math.hypot(source[0] - row[3], source[1] - row[4], source[2] - row[5]);
      const kind = residual <= this.inlierRadius ? "inlier" : "outlier";
      const start = this.after ? Array.from(source) : row.slice(0, 3);
      lines[kind].push(...start, ...row.slice(3, 6));
      if (kind === "inlier") inlierTargets.push(...row.slice(3, 6));
    });
    const overlay = { depthTest: false, transparent: true };
    this.addObject(THREE.LineSegments, lines.inlier,
      new THREE.LineBasicMaterial({ color: INLIER_COLOUR, ...overlay }));
    this.addObject(THREE.LineSegments, lines.outlier,
      new THREE.LineBasicMaterial({ color: OUTLIER_COLOUR, opacity: OUTLIER_OPACITY, ...overlay }));
    this.addObject(THREE.Points, inlierTargets, new THREE.PointsMaterial({
      color: INLIER_COLOUR, size: INLIER_POINT_SIZE_PX, sizeAttenuation: false, ...overlay,
    }));
  }

  addObject(Kind, positions, material) {
    const geometry = new THREE.BufferGeometry();
    geometry.setAttribute("position", new THREE.Float32BufferAttribute(positions, 3));
    const object = new Kind(geometry, material);
    object.renderOrder = 1; // over the clouds
    this.scene.add(object);
    this.objects.push(object);
  }

  // Look down at the scan's central 96 % from above and behind, at about 45 degrees.
  frame(xyz) {
    const [x0, x1] = quantiles(column(xyz, 0), LOW_QUANTILE, HIGH_QUANTILE);
    const [y0, y1] = quantiles(column(xyz, 1), LOW_QUANTILE, HIGH_QUANTILE);
    const [z0, z1] = quantiles(column(xyz, 2), LOW_QUANTILE, HIGH_QUANTILE);
    const centre = new THREE.Vector3((x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2);
    const radius = Math.max(x1 - x0, y1 - y0, 1) / 2;
    this.controls.target.copy(centre);
    this.camera.position.copy(centre).add(new THREE.Vector3(-0.5 * radius, -0.9 * radius, 0.9 * radius));
    this.camera.near = radius / 1000;
    this.camera.far = radius * 20;
    this.camera.updateProjectionMatrix();
    this.controls.update();
    this.framed = true;
  }

  render() {
    this.renderer.render(this.scene, this.camera);
  }
}
