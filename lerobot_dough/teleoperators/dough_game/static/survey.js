// Renders the questionnaire of thesis appendix A from /api/questionnaire and submits it to /api/survey.
"use strict";

const form = document.getElementById("survey");
const result = document.getElementById("result");
const player = new URLSearchParams(location.search).get("player");

function el(tag, attrs = {}, text = "") {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text) e.textContent = text;
  return e;
}

function renderItem(item) {
  const box = el("div", { class: "item", "data-key": item.key });
  box.appendChild(el("div", { class: "question" }, item.text));
  const choices = el("div", { class: "choices" });
  if (!item.labels.length && item.anchors[0]) choices.appendChild(el("span", { class: "anchor" }, item.anchors[0]));
  item.values.forEach((value, i) => {
    const label = el("label");
    const input = el("input", { type: "radio", name: item.key, value: String(value) });
    label.appendChild(input);
    label.appendChild(document.createTextNode(item.labels.length ? item.labels[i] : String(value)));
    choices.appendChild(label);
  });
  if (!item.labels.length && item.anchors[1]) choices.appendChild(el("span", { class: "anchor" }, item.anchors[1]));
  box.appendChild(choices);
  return box;
}

async function load() {
  const q = await (await fetch("api/questionnaire")).json();
  for (const section of q.sections) {
    const s = el("section", { id: `section-${section.key}` });
    s.appendChild(el("h2", {}, section.title));
    s.appendChild(el("p", { class: "hint" }, section.prompt));
    section.items.forEach((item) => s.appendChild(renderItem(item)));
    form.appendChild(s);
  }
  const c = el("section");
  c.appendChild(el("h2", {}, "Anything else?"));
  c.appendChild(el("textarea", { id: "comment", maxlength: String(q.max_comment_length) }));
  form.appendChild(c);
  const submit = el("button", { type: "submit", id: "submit-survey" }, "Submit");
  form.appendChild(submit);
  form.dataset.items = String(q.sections.reduce((n, s) => n + s.items.length, 0));
}

form.addEventListener("submit", async (ev) => {
  ev.preventDefault();
  const answers = {};
  let missing = 0;
  form.querySelectorAll(".item").forEach((box) => {
    const checked = box.querySelector("input:checked");
    box.classList.toggle("missing", !checked);
    if (checked) answers[box.dataset.key] = Number(checked.value);
    else missing += 1;
  });
  if (missing) {
    result.className = "error";
    result.textContent = `${missing} question(s) still need an answer (marked in red).`;
    return;
  }
  const comment = document.getElementById("comment").value;
  if (comment.trim()) answers.comment = comment;
  const r = await fetch("api/survey", {
    method: "POST",
    headers: { "Content-Type": "application/json" },
    body: JSON.stringify(player ? { answers, player } : { answers }),
  });
  const data = await r.json();
  if (r.ok) {
    result.className = "";
    result.textContent = "Thank you! Your answers were saved.";
    form.hidden = true;
  } else {
    result.className = "error";
    result.textContent = `Not saved: ${data.detail}`;
  }
});

load();
