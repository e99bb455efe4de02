// Loads a .glb with three.js's GLTFLoader (as a web page would, in Node with a few browser
// shims), plays one animation clip with an AnimationMixer and prints what three.js shows at the
// given times, as JSON:
//   {"three": "0.187.0", "clips": [...], "clip": "...", "duration": s,
//    "samples": [{"time": t, "meshes": {MESH: {"weights": {target: w, ...},
//                 "positions": [[x, y, z], ...],          (with --positions MESH: world space,
//                                                          morphed and skinned by three.js)
//                 "normals": {"p50": deg, "p99": deg, "max": deg, "rest_p99": deg}}}}]}
// "normals" compares the normals three.js's shader uses (rest normal plus the weighted morph
// normal offsets, renormalised) with the true normals of the morphed geometry
// (BufferGeometry.computeVertexNormals); "rest_p99" is the same for the rest normals alone
// (what a file without morph normals shows). MESH is the glTF mesh's name (`mesh{i}` when it
// has none; `NAME#p` for primitive p of a mesh of several), whichever nodes show it (the last
// node showing it wins).
//
// Usage: node tests/three_check.mjs FILE.glb --times 0,0.5,1 [--clip NAME] [--positions MESH]...
// Exit status: 0 on success, 2 when the file cannot be loaded or has no such clip.
import { readFile } from "node:fs/promises";

// Browser globals GLTFLoader touches while loading textures: images decode to a 1×1 bitmap.
globalThis.self ??= globalThis;
globalThis.createImageBitmap ??= async () => ({ width: 1, height: 1, close() {} });
const realFetch = globalThis.fetch;
globalThis.fetch = async (url, options) =>
  String(url).startsWith("blob:") || String(url).startsWith("data:")
    ? new Response(new Blob([new Uint8Array(1)]))
    : realFetch(url, options);

const THREE = await import("three");
const { GLTFLoader } = await import("three/examples/jsm/loaders/GLTFLoader.js");
// EXT_meshopt_compression, as a web page loading a gltfpack / glTF-Transform file sets it up.
const { MeshoptDecoder } = await import("three/examples/jsm/libs/meshopt_decoder.module.js");

function usage(message) {
  console.error(`${message}\nusage: node tests/three_check.mjs FILE.glb --times T,T,... [--clip NAME] [--positions MESH]...`);
  process.exit(2);
}

const args = process.argv.slice(2);
const file = args.shift();
if (!file) usage("no file");
let times = [0];
let clipName = null;
const positionsOf = new Set();
while (args.length) {
  const a = args.shift();
  if (a === "--times") times = args.shift().split(",").map(Number);
  else if (a === "--clip") clipName = args.shift();
  else if (a === "--positions") positionsOf.add(args.shift());
  else usage(`unknown argument ${a}`);
}

const bytes = await readFile(file);
const buffer = bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + bytes.byteLength);
const warnings = [];
const gltf = await new Promise((resolve, reject) => {
  const warn = console.warn;
  console.warn = (...m) => warnings.push(m.join(" "));
  new GLTFLoader().setMeshoptDecoder(MeshoptDecoder).parse(buffer, "", (g) => { console.warn = warn; resolve(g); }, (e) => { console.warn = warn; reject(e); });
}).catch((e) => { console.error(`${file}: ${e?.message ?? e}`); process.exit(2); });

const clips = gltf.animations;
const clip = clipName === null ? clips[0] : clips.find((c) => c.name === clipName);
if (!clip) usage(`${file}: no clip ${clipName ?? "(none in the file)"}; it has: ${clips.map((c) => c.name).join(", ")}`);

const scene = gltf.scene;
const mixer = new THREE.AnimationMixer(scene);
// Played once and held at the end: a looping action wraps t = duration back to the first key.
const action = mixer.clipAction(clip);
action.setLoop(THREE.LoopOnce, 1);
action.clampWhenFinished = true;
action.play();
const meshes = [];
scene.traverse((o) => { if (o.isMesh && o.morphTargetInfluences) meshes.push(o); });

/** Local morphed positions (three.js's relative morph targets: base + Σ w·Δ). */
function morphedLocal(mesh) {
  const g = mesh.geometry;
  const base = g.attributes.position;
  const morphs = g.morphAttributes.position ?? [];
  const w = mesh.morphTargetInfluences;
  const out = new Float32Array(base.count * 3);
  for (let i = 0; i < base.count; i++) {
    out[3 * i] = base.getX(i); out[3 * i + 1] = base.getY(i); out[3 * i + 2] = base.getZ(i);
  }
  morphs.forEach((m, t) => {
    if (!w[t]) return;
    for (let i = 0; i < base.count; i++) {
      out[3 * i] += w[t] * m.getX(i); out[3 * i + 1] += w[t] * m.getY(i); out[3 * i + 2] += w[t] * m.getZ(i);
    }
  });
  return out;
}

function angleStats(mesh) {
  const g = mesh.geometry;
  const rest = g.attributes.normal;
  if (!rest) return null;
  const moved = new THREE.BufferGeometry();
  moved.setAttribute("position", new THREE.BufferAttribute(morphedLocal(mesh), 3));
  if (g.index) moved.setIndex(g.index);
  moved.computeVertexNormals();
  const truth = moved.attributes.normal;
  const offsets = g.morphAttributes.normal ?? [];
  const w = mesh.morphTargetInfluences;
  const shader = new THREE.Vector3(), t = new THREE.Vector3(), r = new THREE.Vector3();
  const angles = [], restAngles = [];
  for (let i = 0; i < rest.count; i++) {
    shader.fromBufferAttribute(rest, i);
    r.copy(shader);
    offsets.forEach((m, k) => { if (w[k]) shader.addScaledVector(t.fromBufferAttribute(m, i), w[k]); });
    t.fromBufferAttribute(truth, i);
    if (t.lengthSq() === 0) continue;
    angles.push(THREE.MathUtils.radToDeg(shader.angleTo(t)));
    restAngles.push(THREE.MathUtils.radToDeg(r.angleTo(t)));
  }
  const q = (a, p) => { const s = [...a].sort((x, y) => x - y); return s.length ? s[Math.min(s.length - 1, Math.ceil(p * s.length) - 1)] : 0; };
  return { p50: q(angles, 0.5), p99: q(angles, 0.99), max: q(angles, 1), rest_p99: q(restAngles, 0.99) };
}

/** The glTF mesh (and primitive, when it has several) a three.js mesh was made from. */
function gltfMeshName(mesh) {
  const a = gltf.parser.associations.get(mesh);
  if (!a || a.meshes === undefined) return mesh.name;
  const m = gltf.parser.json.meshes[a.meshes];
  const base = m.name ?? `mesh${a.meshes}`;
  return m.primitives.length > 1 ? `${base}#${a.primitives}` : base;
}

const samples = [];
for (const time of times) {
  mixer.setTime(time);
  scene.updateMatrixWorld(true);
  const out = {};
  for (const mesh of meshes) {
    const name = gltfMeshName(mesh);
    const weights = {};
    for (const [target, index] of Object.entries(mesh.morphTargetDictionary ?? {})) {
      weights[target] = mesh.morphTargetInfluences[index];
    }
    const entry = { weights };
    if (positionsOf.has(name)) {
      const v = new THREE.Vector3();
      const count = mesh.geometry.attributes.position.count;
      entry.positions = [];
      for (let i = 0; i < count; i++) {
        mesh.getVertexPosition(i, v);
        v.applyMatrix4(mesh.matrixWorld);
        entry.positions.push([v.x, v.y, v.z]);
      }
      entry.normals = angleStats(mesh);
    }
    out[name] = entry;
  }
  samples.push({ time, meshes: out });
}
console.log(JSON.stringify({
  three: THREE.REVISION,
  clips: clips.map((c) => c.name),
  clip: clip.name,
  duration: clip.duration,
  warnings,
  samples,
}));
