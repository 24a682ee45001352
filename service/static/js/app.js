// The page's wiring: two scan files (drop, pick, or the bundled sample), their display points,
// POST /register with upload progress, and the answer in the 3D view and as fields.
import { DecodeError, decimate, decodeLocally, formatOf } from "./decode.js";
import { errorLine, hideAnswer, hideError, showAnswer, showError } from "./answer.js";
import { RegistrationView } from "./view.js";

const $ = (id) => document.getElementById(id);
const PARTS = ["source", "target"];
const KEY_STORAGE = "ugp-api-key"; // sessionStorage: the key stays in this browser tab
const INLIER_RADIUS_M = Number(document.body.dataset.inlierRadius);

const state = {
  files: { source: null, target: null }, // File objects sent to /register, whole
  truth: null, // the sample pair's true transform while the sample is loaded
  answer: null,
};

let view = null;
try {
  view = new RegistrationView($("canvas-holder"));
} catch (error) {
  // No WebGL (disabled, or no GPU path): the page still registers and shows the answer.
  const notice = document.createElement("p");
  notice.className = "notice";
  notice.textContent = `3D view unavailable: ${error.message}`;
  $("canvas-holder").append(notice);
}

function keyHeaders() {
  const key = $("api-key").value.trim();
  return key ? { "X-API-Key": key } : {};
}

function setStatus(part, text, bad = false) {
  const status = $(`status-${part}`);
  status.textContent = text;
  status.classList.toggle("bad", bad);
}

async function parseJson(text) {
  try {
    return JSON.parse(text);
  } catch {
    return null;
  }
}

// Display points of one file: decoded here when the format is a plain array, else by the service.
async function displayPoints(file) {
  const format = formatOf(file.name, $("format").value);
  let xyz = null;
  try {
    xyz = decodeLocally(await file.arrayBuffer(), format);
  } catch (error) {
    if (!(error instanceof DecodeError)) throw error;
    // The service's reader has the final word (and the exact error text); ask it.
  }
  if (xyz) return { xyz: decimate(xyz), total: xyz.length / 3 };
  const form = new FormData();
  form.append("cloud", file, file.name);
  if ($("format").value) form.append("format", $("format").value);
  const response = await fetch("/v1/preview", { method: "POST", body: form, headers: keyHeaders() });
  const body = await parseJson(await response.text());
  if (!response.ok) return { error: errorLine(response.status, body) };
  return { xyz: Float32Array.from(body.points.flat()), total: body.num_points };
}

async function setFile(part, file, truth = null) {
  state.files[part] = file;
  state.truth = truth;
  state.answer = null;
  hideAnswer();
  hideError();
  updateControls();
  setStatus(part, `${file.name}: reading…`);
  let shown;
  try {
    shown = await displayPoints(file);
  } catch (error) {
    shown = { error: `cannot display (${error.message})` };
  }
  if (state.files[part] !== file) return; // replaced while it was read
  if (shown.error) {
    setStatus(part, `${file.name}: ${shown.error}`, true);
    return;
  }
  const count = shown.xyz.length / 3;
  setStatus(part, `${file.name}: ${shown.total.toLocaleString("en")} points` +
    (count < shown.total ? ` (showing ${count.toLocaleString("en")})` : ""));
  view?.setCloud(part, shown.xyz);
}

function updateControls() {
  $("register").disabled = !(state.files.source && state.files.target);
  $("show-after").disabled = !state.answer;
  $("show-correspondences").disabled = !(state.answer && state.answer.correspondences);
  if (!state.answer) $("show-before").checked = true;
  view?.setOptions({
    after: $("show-after").checked,
    colourBy: $("colour-by").value,
    showCorrespondences: $("show-correspondences").checked,
  });
}

async function loadSample() {
  const fetchOk = async (url) => {
    const response = await fetch(url);
    if (!response.ok) throw new Error(`${url}: HTTP ${response.status}`);
    return response;
  };
  try {
    const pair = await (await fetchOk("/sample/pair.json")).json();
    const fetchFile = async (url, name) => new File([await (await fetchOk(url)).blob()], name);
    const [source, target] = await Promise.all([
      fetchFile(pair.source, "sample-source.bin"), fetchFile(pair.target, "sample-target.bin"),
    ]);
    await Promise.all([
      setFile("source", source, pair.transform), setFile("target", target, pair.transform),
    ]);
  } catch {
    showError(0, null, null); // the sample comes from the service: it could not be reached
  }
}

function showProgress(fraction, text) {
  $("progress-box").hidden = false;
  if (fraction === null) $("progress").removeAttribute("value"); // indeterminate
  else $("progress").value = fraction;
  $("progress-text").textContent = text;
}

// XMLHttpRequest, not fetch: only it reports upload progress.
function register() {
  const form = new FormData();
  for (const part of PARTS) form.append(part, state.files[part], state.files[part].name);
  form.append("estimator", $("estimator").value);
  if ($("format").value) form.append("format", $("format").value);
  form.append("return_correspondences", String($("return-correspondences").checked));
  const request = new XMLHttpRequest();
  request.open("POST", "/register");
  for (const [name, value] of Object.entries(keyHeaders())) request.setRequestHeader(name, value);
  const started = performance.now();
  let timer = null;
  const computing = () => {
    const seconds = ((performance.now() - started) / 1000).toFixed(1);
    showProgress(null, `registering… ${seconds} s`);
  };
  request.upload.onprogress = (event) => {
    if (event.lengthComputable) {
      showProgress(event.loaded / event.total,
        `uploading ${Math.round((100 * event.loaded) / event.total)} %`);
    }
  };
  request.upload.onload = () => {
    computing();
    timer = setInterval(computing, 100);
  };
  const finish = () => {
    clearInterval(timer);
    $("progress-box").hidden = true;
    $("register").disabled = false;
  };
  request.onload = async () => {
    finish();
    const body = await parseJson(request.responseText);
    if (request.status === 200 && body) {
      state.answer = body;
      showAnswer(body, state.truth);
      view?.setAnswer(body.transform, body.correspondences, INLIER_RADIUS_M);
      $("show-after").checked = true;
      updateControls();
    } else {
      showError(request.status, body, request.getResponseHeader("Retry-After"));
    }
  };
  request.onerror = () => {
    finish();
    showError(0, null, null);
  };
  hideError();
  hideAnswer();
  state.answer = null;
  updateControls();
  $("register").disabled = true;
  showProgress(0, "uploading…");
  request.send(form);
}

function download() {
  const blob = new Blob([JSON.stringify(state.answer, null, 2)], { type: "application/json" });
  const link = document.createElement("a");
  link.href = URL.createObjectURL(blob);
  link.download = "registration.json";
  link.click();
  setTimeout(() => URL.revokeObjectURL(link.href), 0);
}

function wireDropZone(part) {
  const zone = $(`drop-${part}`);
  const input = $(`file-${part}`);
  input.addEventListener("change", () => input.files[0] && setFile(part, input.files[0]));
  zone.addEventListener("dragover", (event) => {
    event.preventDefault();
    zone.classList.add("over");
  });
  zone.addEventListener("dragleave", () => zone.classList.remove("over"));
  zone.addEventListener("drop", (event) => {
    event.preventDefault();
    zone.classList.remove("over");
    const file = event.dataTransfer.files[0];
    if (file) setFile(part, file);
  });
}

$("api-key").value = sessionStorage.getItem(KEY_STORAGE) || "";
$("api-key").addEventListener("input", () => sessionStorage.setItem(KEY_STORAGE, $("api-key").value));
PARTS.forEach(wireDropZone);
// A file dropped beside the zones would make the browser leave the page to open it.
for (const type of ["dragover", "drop"]) window.addEventListener(type, (event) => event.preventDefault());
$("load-sample").addEventListener("click", loadSample);
$("register").addEventListener("click", register);
$("download").addEventListener("click", download);
// A format chosen by hand changes how the chosen files read: show them again.
$("format").addEventListener("change", () => {
  for (const part of PARTS) if (state.files[part]) setFile(part, state.files[part], state.truth);
});
for (const id of ["show-before", "show-after", "colour-by", "show-correspondences"]) {
  $(id).addEventListener("change", updateControls);
}
document.body.dataset.ready = "true"; // the scripts loaded and wired the page (tests wait on it)
