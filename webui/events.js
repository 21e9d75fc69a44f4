// The gateway's event websocket (/ws): subscribes once, hands events to listeners, and after a drop
// reconnects with after=<last event id>, so the gateway replays what the page missed (each event
// carries its log id; replayed ones are marked "replayed"), then goes on live.
import { token } from "./api.js";

const TOPICS = ["robot.pose", "robot.*.task.progress", "transaction.*", "task.*", "trigger.*", "llm.**"];
// Quiet time after the last replayed event before the resume counts as caught up.
const SETTLE_MS = 300;

export class EventStream {
  // onStatus(state): "online", "reconnecting", "offline" or "refused"; onNote(text): a line for the user.
  constructor(onEvent, onStatus, onNote = () => {}) {
    this.onEvent = onEvent;
    this.onStatus = onStatus;
    this.onNote = onNote;
    this.socket = null;
    this.retry = null;
    this.lastId = null;
    this.replayed = 0;
    this.settle = null;
    this.dropped = false;
  }

  connect() {
    clearTimeout(this.retry);
    if (this.socket) this.socket.close();
    const scheme = location.protocol === "https:" ? "wss" : "ws";
    let query = `token=${encodeURIComponent(token())}&topics=${TOPICS.join(",")}`;
    const resuming = this.dropped && this.lastId !== null;
    if (resuming) query += `&after=${this.lastId}`;
    const socket = new WebSocket(`${scheme}://${location.host}/ws?${query}`);
    this.socket = socket;
    this.replayed = 0;
    socket.onopen = () => {
      this.onStatus("online");
      if (resuming) this.armSettle();
      else if (this.dropped) this.onNote("Reconnected; events from the gap may be missing.");
      this.dropped = false;
    };
    socket.onmessage = (message) => this.receive(JSON.parse(message.data));
    socket.onclose = (event) => {
      if (this.socket !== socket) return;
      clearTimeout(this.settle);
      this.settle = null;
      // 1008: the token was refused; retrying with the same one cannot help.
      if (event.code === 1008) { this.onStatus("refused"); return; }
      if (!this.dropped) this.onNote("Connection to the gateway lost; reconnecting…");
      this.dropped = true;
      this.onStatus("reconnecting");
      this.retry = setTimeout(() => this.connect(), 1000);
    };
  }

  receive(data) {
    // Before any event: resume from where the subscription started, not from nothing.
    if (data.op === "subscribed" && this.lastId === null && typeof data.last_id === "number") {
      this.lastId = data.last_id;
      return;
    }
    if (data.op === "error" && data.expired) {
      this.onNote(`Some events were lost while disconnected: ${data.message}`);
      return;
    }
    if (data.op !== "event") return;
    const event = data.event;
    if (typeof event.id === "number") {
      if (this.lastId !== null && event.id <= this.lastId) return;  // seen already
      this.lastId = event.id;
    }
    if (event.replayed) {
      this.replayed += 1;
      if (this.settle !== null) this.armSettle();
    } else {
      this.settled();
    }
    this.onEvent(event);
  }

  armSettle() {
    clearTimeout(this.settle);
    this.settle = setTimeout(() => this.settled(), SETTLE_MS);
  }

  settled() {
    if (this.settle === null) return;
    clearTimeout(this.settle);
    this.settle = null;
    const n = this.replayed;
    this.onNote(`Resumed: ${n} missed event${n === 1 ? "" : "s"} replayed.`);
  }
}
