// Rendering of the service's answers into the page: a registration's fields by name, and every
// refusal's {"error": {field, problem, allowed}} body, with 503 told as "busy, retry".

const $ = (id) => document.getElementById(id);

function cell(tag, text) {
  const element = document.createElement(tag);
  element.textContent = text;
  return element;
}

function fill(table, rows) {
  table.replaceChildren(...rows.map((cells) => {
    const tr = document.createElement("tr");
    tr.append(...cells);
    return tr;
  }));
}

// Rotation angle (degrees) and translation distance (metres) between two (4, 4) transforms.
export function transformError(estimate, truth) {
  let trace = 0;
  for (let i = 0; i < 3; i++) {
    for (let k = 0; k < 3; k++) trace += estimate[k][i] * truth[k][i]; // trace(estimate^T truth)
  }
  const cosine = Math.min(1, Math.max(-1, (trace - 1) / 2));
  const dt = [0, 1, 2].map((i) => estimate[i][3] - truth[i][3]);
  return { degrees: (Math.acos(cosine) * 180) / Math.PI, metres: Math.hypot(...dt) };
}

export function showAnswer(answer, truth) {
  $("answer").hidden = false;
  const ok = $("answer-ok");
  ok.textContent = answer.ok ? "yes" : "no";
  ok.className = answer.ok ? "yes" : "no";
  $("answer-confidence").textContent = answer.confidence.toFixed(3);
  $("answer-inliers").textContent = `${answer.inliers} of ${answer.num_correspondences} correspondences`;
  // More than one attempt: the fallback chain answered; name every estimator it tried.
  const tried = (answer.attempts || []).map((attempt) => attempt.estimator);
  $("answer-estimator").textContent =
    tried.length > 1 ? `${answer.estimator} (tried ${tried.join(", ")})` : answer.estimator;
  $("answer-model").textContent = `${answer.model.name} ${answer.model.version}`;
  $("answer-cache").textContent =
    `source ${answer.cache.source_hit ? "yes" : "no"}, target ${answer.cache.target_hit ? "yes" : "no"}`;
  fill($("transform"), answer.transform.map((row) => row.map((value) => cell("td", value.toFixed(4)))));
  fill($("timings"), Object.entries(answer.timings_ms).map(
    ([stage, ms]) => [cell("th", stage), cell("td", ms.toFixed(1))]));
  $("answer-json").textContent = JSON.stringify(answer, null, 2);
  $("truth-label").hidden = $("answer-truth").hidden = !truth;
  if (truth) {
    const error = transformError(answer.transform, truth);
    $("answer-truth").textContent =
      `rotation ${error.degrees.toFixed(3)}°, translation ${error.metres.toFixed(3)} m (sample pair)`;
  }
}

export function hideAnswer() {
  $("answer").hidden = true;
}

// status: HTTP status (0 when the service could not be reached); body: parsed JSON or null.
export function showError(status, body, retryAfter) {
  const box = $("error");
  box.hidden = false;
  const parts = [];
  const detail = body && body.error;
  if (status === 0) {
    parts.push(cell("span", "Could not reach the service: is it running?"));
  } else if (status === 503) {
    const when = retryAfter ? ` in ${retryAfter} s` : "";
    parts.push(cell("span", `The service is busy, retry${when}.`));
    parts[0].className = "error-status";
  } else {
    parts.push(cell("span", `HTTP ${status}`));
    parts[0].className = "error-status";
  }
  if (detail) {
    const field = cell("span", detail.field);
    field.className = "error-field";
    const problem = cell("span", detail.problem);
    problem.className = "error-problem";
    const allowed = cell("span", detail.allowed);
    allowed.className = "error-allowed";
    parts.push(" — ", field, ": ", problem, ". Allowed: ", allowed, ".");
  } else if (status !== 0 && status !== 503) {
    parts.push(" — the service's answer was not the documented error body.");
  }
  box.replaceChildren(...parts);
}

export function hideError() {
  $("error").hidden = true;
  $("error").replaceChildren();
}

// One line for a file's preview status, from an error answer of /v1/preview.
export function errorLine(status, body) {
  if (status === 503) return "the service is busy, retry";
  const detail = body && body.error;
  return detail ? `${detail.problem} (allowed: ${detail.allowed})` : `HTTP ${status}`;
}
