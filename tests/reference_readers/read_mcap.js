// MCAP files read by the TypeScript reference reader (@mcap/core: the library Foxglove
// reads MCAP files with), for tests/test_foxglove.py. Usage: node read_mcap.js FILE...
// For each file, one JSON object on a single stdout line (an array of them): the indexed
// reader's messages per topic (chunk CRCs validated, each JSON payload parsed as strict
// UTF-8 JSON, log times in order, counts against the statistics, every jsonschema schema
// parsed), its metadata record names, and the stream reader's message count over the
// whole file (every record parsed, CRCs validated); "errors" lists what failed.
const fs = require("fs/promises");
const { McapIndexedReader, McapStreamReader } = require("@mcap/core");
const { FileHandleReadable } = require("@mcap/nodejs");
const { loadDecompressHandlers } = require("@mcap/support");

async function one(path, handlers) {
  const out = { file: path, topics: {}, metadata: [], errors: [] };
  const fh = await fs.open(path, "r");
  try {
    const reader = await McapIndexedReader.Initialize({ readable: new FileHandleReadable(fh), decompressHandlers: handlers });
    const counts = {};
    let prev = -1n;
    for await (const m of reader.readMessages({ validateCrcs: true })) {
      const ch = reader.channelsById.get(m.channelId);
      counts[ch.topic] = (counts[ch.topic] || 0) + 1;
      if (m.logTime < prev) out.errors.push(`log time order at ${ch.topic}`);
      prev = m.logTime;
      if (ch.messageEncoding === "json") JSON.parse(new TextDecoder("utf-8", { fatal: true }).decode(m.data));
    }
    for (const [id, ch] of reader.channelsById) {
      const want = Number(reader.statistics.channelMessageCounts.get(id) ?? 0n);
      if ((counts[ch.topic] || 0) !== want) out.errors.push(`${ch.topic}: ${counts[ch.topic]} read, statistics ${want}`);
      const s = reader.schemasById.get(ch.schemaId);
      if (s && s.encoding === "jsonschema") JSON.parse(new TextDecoder().decode(s.data));
    }
    for await (const md of reader.readMetadata()) out.metadata.push(md.name);
    out.topics = counts;
  } catch (e) { out.errors.push(`indexed: ${e.message}`); } finally { await fh.close(); }
  try {
    const s = new McapStreamReader({ decompressHandlers: handlers, validateCrcs: true });
    s.append(await fs.readFile(path));
    let n = 0, rec;
    while ((rec = s.nextRecord())) { if (rec.type === "Message") n++; }
    if (!s.done()) out.errors.push("stream: not done");
    out.stream_messages = n;
  } catch (e) { out.errors.push(`stream: ${e.message}`); }
  return out;
}
(async () => {
  const handlers = await loadDecompressHandlers();
  const res = [];
  for (const p of process.argv.slice(2)) res.push(await one(p, handlers));
  console.log(JSON.stringify(res));
})();
