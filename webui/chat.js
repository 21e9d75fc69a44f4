// The chat of thesis figure 4.2: the state lives on the server, per session; the page shows the transcript.
import { api, ApiError } from "./api.js";
import { progressBlock } from "./activity.js";
import { el } from "./dom.js";

const SESSION_KEY = "txrobot.chat";
const PLACEHOLDER = {
  start: "Tell the robots what to do…",
  choosing: "Type a choice number, or q to go back",
  generating: "The language model is thinking…",
  evaluating: "Checking the choice on the twin…",
};

export class Chat {
  constructor({ root, transcript, form, input, button, pending, onVerdict, onRender, onError }) {
    Object.assign(this, { root, transcript, form, input, button, pending, onVerdict, onRender, onError });
    this.session = null;
    this.shown = 0;
    this.lists = new Map(); // seq → the rendered choices message and its choice count (the list grows)
    this.readOnly = false; // a viewer token: watch only (the server refuses sending and picking with 403)
    form.addEventListener("submit", (event) => {
      event.preventDefault();
      const text = input.value.trim();
      if (text) this.send(text);
    });
  }

  async start() {
    const saved = sessionStorage.getItem(SESSION_KEY);
    if (saved) {
      try { return this.show(await api("GET", `/chat/sessions/${encodeURIComponent(saved)}`)); } catch (error) {
        if (!(error instanceof ApiError && error.status === 404)) throw error;
      }
    }
    this.transcript.replaceChildren();
    this.shown = 0;
    this.lists.clear();
    const session = await api("POST", "/chat/sessions");
    sessionStorage.setItem(SESSION_KEY, session.id);
    this.show(session);
  }

  // Watch only: the transcript and the choices stay visible, the controls say why they are off.
  setReadOnly(readOnly, why) {
    this.readOnly = readOnly;
    this.root.dataset.readonly = readOnly ? "true" : "false";
    this.input.title = this.button.title = readOnly ? why : "";
    if (this.session) this.show(this.session);
  }

  async send(text) { return this.call("messages", { text }, text); }

  // llm.choice.ready / llm.choices.ready: the greedy choice comes first, the sampled ones join the list
  // on offer; the session (GET) has them, so the typed numbers and the list agree.
  // An event that lands while a message is in flight may be about its answer: look again after it.
  async joined(payload) {
    if (this.calling) { this.stale = true; return; }
    if (!this.session || this.session.request !== payload.request || this.session.state !== "choosing") return;
    await this.refresh();
  }

  async refresh() {
    try { this.show(await api("GET", `/chat/sessions/${encodeURIComponent(this.session.id)}`)); } catch { /* next event */ }
  }

  async pick(number) { return this.call("pick", { choice: number }, String(number)); }

  async call(path, body, echo) {
    const busy = this.session.state === "start" ? "generating" : "evaluating";
    this.setBusy(busy, echo);
    this.calling = true;
    this.stale = false;
    try {
      this.show(await api("POST", `/chat/sessions/${encodeURIComponent(this.session.id)}/${path}`, body));
      this.input.value = "";
    } catch (error) {
      if (error instanceof ApiError && error.status === 404) {
        this.onError("The chat session expired; a new one was started.");
        sessionStorage.removeItem(SESSION_KEY);
        await this.start();
      } else {
        this.onError(error.message);
        this.show(this.session);
      }
    } finally {
      this.calling = false;
      this.input.focus();
    }
    if (this.stale && this.session.state === "choosing") await this.refresh();
  }

  setBusy(state, echo) {
    this.root.dataset.state = state;
    this.input.disabled = this.button.disabled = true;
    this.input.placeholder = PLACEHOLDER[state];
    this.pending.textContent = state === "generating" ? `Generating choices for “${echo}”…` : `Checking “${echo}”…`;
    this.pending.hidden = false;
  }

  show(session) {
    this.session = session;
    for (const message of session.messages) {
      if (message.seq <= this.shown) {
        this.regrow(message);
        continue;
      }
      const item = this.render(message);
      this.transcript.append(item);
      if (message.kind === "choices") this.lists.set(message.seq, { item, count: message.choices.length, text: message.text });
      this.shown = message.seq;
      if (message.kind === "verdict" && message.execution) this.onVerdict(message.execution);
    }
    // Only the choices on offer can be picked; older lists stay readable.
    for (const button of this.transcript.querySelectorAll("button.choice")) {
      button.disabled = this.readOnly || !(session.state === "choosing" && button.dataset.request === session.request);
    }
    this.root.dataset.state = session.state;
    this.pending.hidden = true;
    this.input.disabled = this.button.disabled = this.readOnly;
    this.input.placeholder = this.readOnly ? "Watch only: a viewer token cannot send" : PLACEHOLDER[session.state] || "";
    this.transcript.lastElementChild?.scrollIntoView({ block: "end" });
    this.onRender();
  }

  // A choices message shown before its sampled choices arrived: render it again with them.
  regrow(message) {
    const shown = this.lists.get(message.seq);
    if (!shown || (shown.count === message.choices.length && shown.text === message.text)) return;
    const item = this.render(message);
    shown.item.replaceWith(item);
    this.lists.set(message.seq, { item, count: message.choices.length, text: message.text });
  }

  render(message) {
    const classes = ["msg", message.role, message.kind];
    const verdict = message.execution && message.execution.verdict;
    if (message.kind === "verdict") classes.push(message.execution.executed ? "passed" : "rejected");
    const item = el("li", { class: classes.join(" "), "data-seq": message.seq, "data-kind": message.kind });
    // e.g. "retried once: <reasons>" when the model was asked again (self-correction): small, muted
    if (message.note) item.append(el("div", { class: "note", text: message.note }));
    item.append(el("div", { class: "text", text: message.text }));
    if (message.kind === "choices") item.append(this.renderChoices(message));
    if (verdict && verdict.reasons && verdict.reasons.length && !message.execution.executed) {
      item.append(el("ul", { class: "reasons" }, ...verdict.reasons.map((r) => el("li", { text: r.message }))));
    }
    if (message.execution && message.execution.transaction) item.append(progressBlock(message.execution.transaction));
    return item;
  }

  renderChoices(message) {
    return el("ol", { class: "choices", "aria-label": "Choices" }, ...message.choices.map((choice, i) => {
      const number = i + 1;
      const button = el("button", { type: "button", class: "choice", "data-number": number,
        "data-request": message.request, "aria-label": `Choice ${number}: ${choice.sentences.join(". ")}`,
        onclick: () => this.pick(number) },
      el("span", { class: "number", text: `${number}.` }), " ", el("span", { text: choice.sentences.join(". ") }));
      const json = el("details", { class: "json" }, el("summary", { text: "JSON" }),
        el("pre", { text: JSON.stringify(choice.json, null, 2) }));
      return el("li", {}, button, json);
    }));
  }
}
