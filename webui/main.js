// Wires the page: token entry (or a login link), the token's role, chat, map, activity panel,
// emergency stop, event stream.
import { api, ApiError, setToken, takeTokenFromFragment, token } from "./api.js";
import { Activity } from "./activity.js";
import { Chat } from "./chat.js";
import { EventStream } from "./events.js";
import { ApartmentMap } from "./map.js";

const $ = (id) => document.getElementById(id);
const map = new ApartmentMap($("map"), $("robots"));
const activity = new Activity($("transactions"), $("triggers"));

function notify(text, kind = "info") {
  const notice = $("notice");
  notice.textContent = text;
  notice.dataset.kind = kind;
  notice.hidden = !text;
}

const chat = new Chat({
  root: $("chat"), transcript: $("transcript"), form: $("composer"), input: $("message"), button: $("send"),
  pending: $("pending"),
  onVerdict: (execution) => map.showPlanned(execution.verdict),
  onRender: () => activity.render(),
  onError: (text) => notify(text, "error"),
});

const stream = new EventStream((event) => {
  if (event.type === "robot.pose") map.updatePose(event.payload);
  else if (event.type === "llm.choice.ready" || event.type === "llm.choices.ready") chat.joined(event.payload);
  else activity.handle(event);
}, (state) => {
  $("connection").dataset.state = state;
  $("connection").textContent = { refused: "token refused", reconnecting: "reconnecting…" }[state] || state;
}, (note) => notify(note));

async function loadWorld() {
  const [plan, robots, transactions, triggers] = await Promise.all([
    api("GET", "/map"), api("GET", "/robots"), api("GET", "/transactions?limit=20"), api("GET", "/triggers"),
  ]);
  map.draw(plan);
  for (const robot of robots) {
    if (robot.pose) map.updatePose(robot.pose);
    map.setOnline(robot.id, robot.online);
  }
  activity.loadTransactions(transactions);
  activity.loadTriggers(triggers);
}

const WATCH_ONLY = "Watch only: this token is a viewer; sending, picking and the emergency stop need an operator token";

// What the token may do (GET /whoami): a viewer watches, an operator (or admin) acts.
async function applyRole() {
  const who = await api("GET", "/whoami");
  if (!who.role) throw new ApiError(401, { error: { message: "token refused", type: "Unauthorized" } });
  const viewer = who.role === "viewer";
  document.body.dataset.role = who.role;
  $("role").textContent = who.role;
  $("role").hidden = false;
  $("watch-only").hidden = !viewer;
  $("estop").disabled = viewer;
  $("estop").title = viewer ? WATCH_ONLY : "";
  chat.setReadOnly(viewer, WATCH_ONLY);
}

const WARMING = "The language model is warming up; the chat answers once it is ready.";

// What the model's licence asks its users be told (GET /llm "terms": Gemma's Notice and use
// restrictions), under the chat.
function showTerms(status) {
  $("model-terms").textContent = status.terms || "";
  $("model-terms").hidden = !status.terms;
}

// After a start the model warms for a few seconds (GET /llm says "warming"); a message sent meanwhile
// waits for it, so say why.
async function watchWarmUp() {
  try {
    let status = await api("GET", "/llm");
    showTerms(status);
    while (status.state === "warming") {
      notify(WARMING);
      await new Promise((resolve) => setTimeout(resolve, 1000));
      status = await api("GET", "/llm");
    }
  } catch { /* no language model: the chat says so when used */ }
  if ($("notice").textContent === WARMING) notify("");
}

async function connect() {
  $("token-form").hidden = Boolean(token());
  if (!token()) { $("token-input").focus(); return; }
  try {
    await applyRole();
    stream.connect();
    await loadWorld();
    await chat.start();
    notify("");
    watchWarmUp();
    if (!chat.readOnly) $("message").focus();
  } catch (error) {
    if (error instanceof ApiError && error.status === 401) {
      setToken("");
      $("token-form").hidden = false;
      $("token-input").focus();
      notify("The token was refused; enter the gateway's token.", "error");
    } else if (error instanceof ApiError) {
      notify(`The gateway answered: ${error.message}`, "error");  // e.g. 503: no language model, so no chat
    } else {
      notify(`Could not reach the gateway: ${error.message}`, "error");
    }
  }
}

$("token-form").addEventListener("submit", (event) => {
  event.preventDefault();
  setToken($("token-input").value.trim());
  $("token-input").value = "";
  connect();
});

$("estop").addEventListener("click", async () => {
  try {
    const stop = await api("POST", "/estop");
    notify(`Emergency stop sent (${stop.id}): every robot halts.`, "error");
  } catch (error) {
    notify(`Emergency stop failed: ${error.message}`, "error");
  }
});

takeTokenFromFragment();
connect();
