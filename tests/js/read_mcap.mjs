// Usage: node read_mcap.mjs FILE -> one JSON line: what the indexed and the streaming readers saw.
import { open } from "node:fs/promises";
import { createReadStream } from "node:fs";
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { FileHandleReadable } from "@mcap/nodejs";
import { loadDecompressHandlers } from "@mcap/support";

const decompressHandlers = await loadDecompressHandlers();
const path = process.argv[2];
const out = { indexed: null, stream: 0, complete: false };
try {
  const fh = await open(path, "r");
  const r = await McapIndexedReader.Initialize({ readable: new FileHandleReadable(fh), decompressHandlers });
  const topics = {};
  for await (const m of r.readMessages()) {
    const topic = r.channelsById.get(m.channelId).topic;
    topics[topic] = (topics[topic] || 0) + 1;
    JSON.parse(new TextDecoder().decode(m.data));
  }
  const schemas = [...r.schemasById.values()].map((s) => [s.name, s.encoding]);
  const metadata = [];
  for await (const md of r.readMetadata()) metadata.push(md.name);
  out.indexed = { topics, schemas, metadata, messageCount: Number(r.statistics?.messageCount ?? -1) };
  await fh.close();
} catch (e) {
  out.indexed = { error: e.message };
}
const s = new McapStreamReader({ decompressHandlers });
for await (const b of createReadStream(path)) {
  s.append(new Uint8Array(b.buffer, b.byteOffset, b.byteLength));
  for (let rec; (rec = s.nextRecord()); ) if (rec.type === "Message") out.stream++;
}
out.complete = s.done();
console.log(JSON.stringify(out));
