// A real Foxglove client: @foxglove/ws-protocol's FoxgloveClient (0.8.0) on the `ws` package,
// offering the subprotocol FoxgloveClient names (foxglove.websocket.v1) unless told otherwise.
//   node ws_protocol_client.js URL TOPICS MIN_MESSAGES TIMEOUT_S [SUBPROTOCOL]
// Subscribes to each of TOPICS (comma-separated) once advertised, and prints one JSON line when
// every one has MIN_MESSAGES messages or TIMEOUT_S has passed: the subprotocol the server
// selected, its capabilities, the messages per topic (count, first log time and data in
// base64), the statuses and every error the client reported.
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const WebSocket = require("ws");

const [url, topicList, minText, timeoutText, offered] = process.argv.slice(2);
const topics = topicList.split(",").filter((t) => t);
const minMessages = Number(minText);
const ws = new WebSocket(url, [offered || FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
const client = new FoxgloveClient({ ws });
const result = { subprotocol: null, capabilities: null, messages: {}, statuses: [], errors: [] };
const bySubscription = new Map();

let finished = false;
function finish(code) {
  if (finished) return;
  finished = true;
  // exit once the line is written: a pipe's writes are asynchronous
  process.stdout.write(JSON.stringify(result) + "\n", () => process.exit(code));
}

function done() {
  return topics.every((t) => (result.messages[t]?.count ?? 0) >= minMessages);
}

setTimeout(() => finish(1), Number(timeoutText) * 1000);
client.on("open", () => { result.subprotocol = ws.protocol; });
client.on("error", (error) => { result.errors.push(String(error?.message ?? error)); });
client.on("close", () => finish(done() ? 0 : 1));
client.on("serverInfo", (info) => { result.capabilities = info.capabilities; });
client.on("status", (status) => { result.statuses.push(status.message); });
client.on("advertise", (channels) => {
  for (const channel of channels) {
    if (topics.includes(channel.topic) && !result.messages[channel.topic]) {
      result.messages[channel.topic] = { count: 0, encoding: channel.encoding };
      bySubscription.set(client.subscribe(channel.id), channel.topic);
    }
  }
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const topic = bySubscription.get(subscriptionId);
  const entry = result.messages[topic];
  if (entry.count++ === 0) {
    entry.logTime = timestamp.toString();
    entry.data = Buffer.from(data.buffer, data.byteOffset, data.byteLength).toString("base64");
  }
  if (done()) {
    client.close();
  }
});
