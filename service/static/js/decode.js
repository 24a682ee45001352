// Scan files decoded in the browser for display: KITTI .bin and .npy, the formats that are plain
// arrays. Other formats (PCD, PLY, LAS/LAZ) return null here and go to POST /v1/preview, so the
// page never carries a second copy of those readers. The registration itself always reads the
// original file on the server, with every point.

// Same cap as the service's /v1/preview (service/preview.py DISPLAY_LIMIT).
export const DISPLAY_LIMIT = 60000;

const KITTI_ROW_BYTES = 16; // float32 x, y, z, intensity
const NPY_MAGIC = [0x93, 0x4e, 0x55, 0x4d, 0x50, 0x59]; // "\x93NUMPY"

export class DecodeError extends Error {}

// "bin" from "000000.BIN"; the format select, when set, wins (as the service's format field does).
export function formatOf(fileName, chosenFormat) {
  if (chosenFormat) return chosenFormat;
  const dot = fileName.lastIndexOf(".");
  return dot < 0 ? "" : fileName.slice(dot + 1).toLowerCase();
}

// ArrayBuffer -> Float32Array of N * 3 (x, y, z rows), or null when the format is not decoded here.
export function decodeLocally(buffer, format) {
  if (format === "bin") return decodeKittiBin(buffer);
  if (format === "npy") return decodeNpy(buffer);
  return null;
}

function decodeKittiBin(buffer) {
  if (buffer.byteLength === 0 || buffer.byteLength % KITTI_ROW_BYTES !== 0) {
    throw new DecodeError(
      `${buffer.byteLength} bytes is not a whole number of 16-byte x, y, z, intensity rows`);
  }
  return selectColumns(new Float32Array(buffer), buffer.byteLength / KITTI_ROW_BYTES, 4);
}

// .npy version 1-3, little-endian float32 or float64, C order, shape (N, 3) or (N, 4); any other
// .npy returns null and is left to the service, whose reader says exactly what it accepts.
function decodeNpy(buffer) {
  const bytes = new Uint8Array(buffer);
  if (bytes.length < 10 || NPY_MAGIC.some((value, i) => bytes[i] !== value)) {
    throw new DecodeError("not a .npy file (no \\x93NUMPY magic)");
  }
  const view = new DataView(buffer);
  const major = bytes[6];
  const headerStart = major === 1 ? 10 : 12;
  const headerLength = major === 1 ? view.getUint16(8, true) : view.getUint32(8, true);
  const header = new TextDecoder("latin1").decode(
    bytes.subarray(headerStart, headerStart + headerLength));
  const descr = /'descr':\s*'([<|=]?)f([48])'/.exec(header);
  const fortran = /'fortran_order':\s*True/.test(header);
  const shape = /'shape':\s*\(\s*(\d+)\s*,\s*([34])\s*,?\s*\)/.exec(header);
  if (!descr || fortran || !shape) return null;
  const itemBytes = Number(descr[2]);
  const rows = Number(shape[1]);
  const columns = Number(shape[2]);
  const dataStart = headerStart + headerLength;
  const dataBytes = rows * columns * itemBytes;
  if (buffer.byteLength - dataStart < dataBytes) {
    throw new DecodeError(`.npy data is truncated: ${buffer.byteLength - dataStart} bytes, ` +
      `shape (${rows}, ${columns}) needs ${dataBytes}`);
  }
  // slice() copies to a fresh buffer, so the typed array is aligned whatever the header length.
  const data = buffer.slice(dataStart, dataStart + dataBytes);
  const values = itemBytes === 4 ? new Float32Array(data) : new Float64Array(data);
  return selectColumns(values, rows, columns);
}

function selectColumns(values, rows, columns) {
  const xyz = new Float32Array(rows * 3);
  for (let i = 0; i < rows; i++) {
    xyz[3 * i] = values[columns * i];
    xyz[3 * i + 1] = values[columns * i + 1];
    xyz[3 * i + 2] = values[columns * i + 2];
  }
  return xyz;
}

// Every k-th finite row, k = ceil(N / limit) (the service's rule), so the scan keeps its spread.
export function decimate(xyz, limit = DISPLAY_LIMIT) {
  const rows = xyz.length / 3;
  const step = Math.max(1, Math.ceil(rows / limit));
  const kept = [];
  for (let i = 0; i < rows; i += step) {
    const x = xyz[3 * i], y = xyz[3 * i + 1], z = xyz[3 * i + 2];
    if (Number.isFinite(x) && Number.isFinite(y) && Number.isFinite(z)) kept.push(x, y, z);
  }
  return new Float32Array(kept);
}
