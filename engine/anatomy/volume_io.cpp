// NRRD and MetaImage volume reading and writing (see volume_io.h).
//
// Format references: teem's NRRD format definition (NRRD0001–NRRD0005,
// teem.sourceforge.net/nrrd/format.html) and the MetaIO documentation as
// implemented by ITK's MetaImageIO.

#include "engine/anatomy/volume_io.h"

#include <zlib.h>

#include <algorithm>
#include <bit>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <limits>
#include <map>
#include <optional>
#include <string_view>
#include <type_traits>
#include <vector>

#include <Eigen/LU>

#include "engine/error.h"
#include "engine/file_util.h"

namespace endo::anatomy {

namespace {

namespace fs = std::filesystem;

constexpr double kMmToM = 1e-3;  // files are millimetres, the engine metres
constexpr double kMToMm = 1e3;

// ---------------------------------------------------------------- text helpers

std::string lower(std::string_view s) {
  std::string out(s);
  for (char& c : out) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return out;
}

std::string_view trim(std::string_view s) {
  std::size_t b = 0;
  std::size_t e = s.size();
  while (b < e && std::isspace(static_cast<unsigned char>(s[b]))) ++b;
  while (e > b && std::isspace(static_cast<unsigned char>(s[e - 1]))) --e;
  return s.substr(b, e - b);
}

std::vector<std::string_view> split_ws(std::string_view s) {
  std::vector<std::string_view> out;
  std::size_t i = 0;
  while (i < s.size()) {
    while (i < s.size() && std::isspace(static_cast<unsigned char>(s[i]))) ++i;
    std::size_t j = i;
    while (j < s.size() && !std::isspace(static_cast<unsigned char>(s[j]))) ++j;
    if (j > i) out.push_back(s.substr(i, j - i));
    i = j;
  }
  return out;
}

// Collapses runs of whitespace to one space (for "unsigned   char").
std::string collapse_ws(std::string_view s) {
  std::string out;
  for (std::string_view t : split_ws(s)) {
    if (!out.empty()) out += ' ';
    out += t;
  }
  return out;
}

// Whole token as a double (accepts a leading '+'; "nan"/"inf" parse and are
// rejected by the callers that need finite values).
bool parse_double(std::string_view tok, double& out) {
  if (!tok.empty() && tok.front() == '+') tok.remove_prefix(1);
  if (tok.empty()) return false;
  const auto r = std::from_chars(tok.data(), tok.data() + tok.size(), out);
  return r.ec == std::errc() && r.ptr == tok.data() + tok.size();
}

bool parse_int(std::string_view tok, long long& out) {
  if (!tok.empty() && tok.front() == '+') tok.remove_prefix(1);
  if (tok.empty()) return false;
  const auto r = std::from_chars(tok.data(), tok.data() + tok.size(), out);
  return r.ec == std::errc() && r.ptr == tok.data() + tok.size();
}

// Shortest text that reads back to the same double (std::to_chars round trip).
std::string num(double v) {
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof(buf), v);
  return std::string(buf, r.ptr);
}

std::string quote(std::string_view s) {
  std::string q(s.substr(0, 60));
  if (s.size() > 60) q += "...";
  return "'" + q + "'";
}

// ---------------------------------------------------------------- voxel types

std::size_t voxel_size(VoxelType t) {
  switch (t) {
    case VoxelType::int8:
    case VoxelType::uint8: return 1;
    case VoxelType::int16:
    case VoxelType::uint16: return 2;
    case VoxelType::int32:
    case VoxelType::uint32:
    case VoxelType::float32: return 4;
    case VoxelType::int64:
    case VoxelType::uint64:
    case VoxelType::float64: return 8;
  }
  return 0;
}

const char* nrrd_type_name(VoxelType t) {
  switch (t) {
    case VoxelType::int8: return "signed char";
    case VoxelType::uint8: return "uchar";
    case VoxelType::int16: return "short";
    case VoxelType::uint16: return "ushort";
    case VoxelType::int32: return "int";
    case VoxelType::uint32: return "uint";
    case VoxelType::int64: return "longlong";
    case VoxelType::uint64: return "ulonglong";
    case VoxelType::float32: return "float";
    case VoxelType::float64: return "double";
  }
  return "";
}

const char* met_type_name(VoxelType t) {
  switch (t) {
    case VoxelType::int8: return "MET_CHAR";
    case VoxelType::uint8: return "MET_UCHAR";
    case VoxelType::int16: return "MET_SHORT";
    case VoxelType::uint16: return "MET_USHORT";
    case VoxelType::int32: return "MET_INT";
    case VoxelType::uint32: return "MET_UINT";
    case VoxelType::int64: return "MET_LONG_LONG";
    case VoxelType::uint64: return "MET_ULONG_LONG";
    case VoxelType::float32: return "MET_FLOAT";
    case VoxelType::float64: return "MET_DOUBLE";
  }
  return "";
}

// NRRD type spellings (teem format spec, "type:" field).
std::optional<VoxelType> nrrd_type_from_name(std::string_view value) {
  static const std::map<std::string, VoxelType> table = {
      {"signed char", VoxelType::int8},          {"int8", VoxelType::int8},
      {"int8_t", VoxelType::int8},               {"uchar", VoxelType::uint8},
      {"unsigned char", VoxelType::uint8},       {"uint8", VoxelType::uint8},
      {"uint8_t", VoxelType::uint8},             {"short", VoxelType::int16},
      {"short int", VoxelType::int16},           {"signed short", VoxelType::int16},
      {"signed short int", VoxelType::int16},    {"int16", VoxelType::int16},
      {"int16_t", VoxelType::int16},             {"ushort", VoxelType::uint16},
      {"unsigned short", VoxelType::uint16},     {"unsigned short int", VoxelType::uint16},
      {"uint16", VoxelType::uint16},             {"uint16_t", VoxelType::uint16},
      {"int", VoxelType::int32},                 {"signed int", VoxelType::int32},
      {"int32", VoxelType::int32},               {"int32_t", VoxelType::int32},
      {"uint", VoxelType::uint32},               {"unsigned int", VoxelType::uint32},
      {"uint32", VoxelType::uint32},             {"uint32_t", VoxelType::uint32},
      {"longlong", VoxelType::int64},            {"long long", VoxelType::int64},
      {"long long int", VoxelType::int64},       {"signed long long", VoxelType::int64},
      {"signed long long int", VoxelType::int64}, {"int64", VoxelType::int64},
      {"int64_t", VoxelType::int64},             {"ulonglong", VoxelType::uint64},
      {"unsigned long long", VoxelType::uint64}, {"unsigned long long int", VoxelType::uint64},
      {"uint64", VoxelType::uint64},             {"uint64_t", VoxelType::uint64},
      {"float", VoxelType::float32},             {"double", VoxelType::float64},
  };
  const auto it = table.find(lower(collapse_ws(value)));
  if (it == table.end()) return std::nullopt;
  return it->second;
}

// MetaIO element types (MET_LONG/MET_ULONG are 4 bytes in MetaIO's size table).
std::optional<VoxelType> met_type_from_name(std::string_view value) {
  static const std::map<std::string, VoxelType> table = {
      {"MET_CHAR", VoxelType::int8},       {"MET_UCHAR", VoxelType::uint8},
      {"MET_SHORT", VoxelType::int16},     {"MET_USHORT", VoxelType::uint16},
      {"MET_INT", VoxelType::int32},       {"MET_UINT", VoxelType::uint32},
      {"MET_LONG", VoxelType::int32},      {"MET_ULONG", VoxelType::uint32},
      {"MET_LONG_LONG", VoxelType::int64}, {"MET_ULONG_LONG", VoxelType::uint64},
      {"MET_FLOAT", VoxelType::float32},   {"MET_DOUBLE", VoxelType::float64},
  };
  std::string key(trim(value));
  for (char& c : key) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  const auto it = table.find(key);
  if (it == table.end()) return std::nullopt;
  return it->second;
}

// ---------------------------------------------------------------- parsed header

enum class Encoding { raw, zlib, text };  // zlib: gzip or zlib stream (auto-detected)

// What a header says about the voxels, independent of the file format.
struct Header {
  std::string file;  // header path, for messages
  VoxelType type = VoxelType::float32;
  std::array<int, 3> size{0, 0, 0};
  Eigen::Vector3d spacing_mm{1.0, 1.0, 1.0};
  Eigen::Vector3d origin_mm{0.0, 0.0, 0.0};
  Eigen::Matrix3d direction = Eigen::Matrix3d::Identity();
  bool big_endian = false;
  Encoding encoding = Encoding::raw;
  std::string data_path;           // empty: data follows the header in `file`
  std::size_t data_offset = 0;     // attached: offset of the data in the header file
  long long byte_skip = 0;         // -1: raw data ends at the end of the file
  long long line_skip = 0;         // lines to skip before the data (NRRD)
  bool skip_after_decompress = true;  // NRRD: byte skip applies to decoded data
  std::optional<long long> compressed_size;  // MetaImage CompressedDataSize
  std::string data_field;          // field that names the data file, for messages
};

std::string where_field(const std::string& file, int line, std::string_view field) {
  return file + ":" + std::to_string(line) + ": field '" + std::string(field) + "'";
}
std::string where_field(const std::string& file, std::string_view field) {
  return file + ": field '" + std::string(field) + "'";
}

// Number of voxels and bytes, with overflow guard.
std::size_t voxel_count_checked(const Header& h, const std::string& where) {
  std::size_t n = 1;
  for (int d = 0; d < 3; ++d) {
    const auto s = static_cast<std::size_t>(h.size[d]);
    if (n > (std::size_t{1} << 46) / s) {
      throw InputError(where, "sizes " + std::to_string(h.size[0]) + " " + std::to_string(h.size[1]) + " " +
                                  std::to_string(h.size[2]) + " are too large",
                       "fewer than 2^46 voxels");
    }
    n *= s;
  }
  return n;
}

// ---------------------------------------------------------------- zlib

struct InflateGuard {
  z_stream* zs;
  ~InflateGuard() { inflateEnd(zs); }
};

// Inflates a gzip or zlib stream (concatenated gzip members allowed) that must
// yield exactly `expected` bytes.
std::string inflate_exact(std::string_view in, std::size_t expected, const std::string& where) {
  z_stream zs{};
  if (inflateInit2(&zs, 15 + 32) != Z_OK) throw InputError(where, "zlib initialisation failed", "a working zlib");
  InflateGuard guard{&zs};
  std::string out;
  // deflate's best ratio is about 1032:1, which bounds what the input can yield.
  out.reserve(std::min(expected, in.size() * 1100 + 1024));
  std::size_t fed = 0;
  constexpr std::size_t kChunkIn = std::size_t{1} << 30;
  std::vector<unsigned char> buf(std::size_t{1} << 17);
  const auto remaining_input = [&] { return static_cast<std::size_t>(zs.avail_in) + (in.size() - fed); };
  for (;;) {
    if (zs.avail_in == 0 && fed < in.size()) {
      const std::size_t n = std::min(kChunkIn, in.size() - fed);
      zs.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(in.data() + fed));
      zs.avail_in = static_cast<uInt>(n);
      fed += n;
    }
    zs.next_out = buf.data();
    zs.avail_out = static_cast<uInt>(buf.size());
    const int ret = inflate(&zs, Z_NO_FLUSH);
    const std::size_t produced = buf.size() - zs.avail_out;
    if (out.size() + produced > expected) {
      throw InputError(where, "compressed data inflates to more than the " + std::to_string(expected) +
                                  " bytes the header's sizes and type need",
                       "header sizes that match the data");
    }
    out.append(reinterpret_cast<const char*>(buf.data()), produced);
    if (ret == Z_STREAM_END) {
      if (remaining_input() == 0) break;
      if (out.size() < expected) {
        inflateReset(&zs);  // another gzip member follows
        continue;
      }
      throw InputError(where, std::to_string(remaining_input()) + " bytes follow the end of the compressed stream",
                       "header sizes that match the data");
    }
    if (ret == Z_BUF_ERROR || (ret == Z_OK && produced == 0 && remaining_input() == 0)) {
      if (remaining_input() == 0) {
        throw InputError(where, "compressed data ends early (truncated): " + std::to_string(out.size()) + " of " +
                                    std::to_string(expected) + " bytes inflated",
                         "a complete gzip/zlib stream");
      }
      continue;
    }
    if (ret != Z_OK) {
      throw InputError(where,
                       "corrupt compressed data (zlib: " + (zs.msg ? std::string(zs.msg) : "error " + std::to_string(ret)) + ")",
                       "a valid gzip/zlib stream");
    }
  }
  if (out.size() != expected) {
    throw InputError(where, "compressed data inflates to " + std::to_string(out.size()) + " bytes",
                     std::to_string(expected) + " bytes (sizes × type size of the header)");
  }
  return out;
}

// Deflates with a gzip wrapper (NRRD "gzip") or a zlib wrapper (MetaIO).
std::string deflate_all(std::string_view in, bool gzip_wrapper, const std::string& where) {
  z_stream zs{};
  if (deflateInit2(&zs, Z_DEFAULT_COMPRESSION, Z_DEFLATED, gzip_wrapper ? 15 + 16 : 15, 8, Z_DEFAULT_STRATEGY) != Z_OK) {
    throw InputError(where, "zlib initialisation failed", "a working zlib");
  }
  struct Guard {
    z_stream* zs;
    ~Guard() { deflateEnd(zs); }
  } guard{&zs};
  std::string out;
  std::vector<unsigned char> buf(std::size_t{1} << 17);
  std::size_t fed = 0;
  constexpr std::size_t kChunkIn = std::size_t{1} << 30;
  for (;;) {
    if (zs.avail_in == 0 && fed < in.size()) {
      const std::size_t n = std::min(kChunkIn, in.size() - fed);
      zs.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(in.data() + fed));
      zs.avail_in = static_cast<uInt>(n);
      fed += n;
    }
    const int flush = (fed == in.size() && zs.avail_in == 0) ? Z_FINISH : Z_NO_FLUSH;
    zs.next_out = buf.data();
    zs.avail_out = static_cast<uInt>(buf.size());
    const int ret = deflate(&zs, flush);
    if (ret == Z_STREAM_ERROR) throw InputError(where, "zlib deflate failed", "a working zlib");
    out.append(reinterpret_cast<const char*>(buf.data()), buf.size() - zs.avail_out);
    if (ret == Z_STREAM_END) break;
  }
  return out;
}

// ---------------------------------------------------------------- decoding voxels

template <class S>
S load_scalar(const unsigned char* p, bool swap) {
  unsigned char b[sizeof(S)];
  std::memcpy(b, p, sizeof(S));
  if (swap) std::reverse(b, b + sizeof(S));
  S v;
  std::memcpy(&v, b, sizeof(S));
  return v;
}

template <class S, class T, class F>
void decode_typed(const unsigned char* src, std::size_t n, bool swap, T* dst, F f) {
  for (std::size_t i = 0; i < n; ++i) dst[i] = f(load_scalar<S>(src + i * sizeof(S), swap));
}

// Binary samples of `type` → dst[i] = f(sample i).
template <class T, class F>
void decode_binary(VoxelType type, const unsigned char* src, std::size_t n, bool swap, T* dst, F f) {
  switch (type) {
    case VoxelType::int8: decode_typed<std::int8_t>(src, n, swap, dst, f); break;
    case VoxelType::uint8: decode_typed<std::uint8_t>(src, n, swap, dst, f); break;
    case VoxelType::int16: decode_typed<std::int16_t>(src, n, swap, dst, f); break;
    case VoxelType::uint16: decode_typed<std::uint16_t>(src, n, swap, dst, f); break;
    case VoxelType::int32: decode_typed<std::int32_t>(src, n, swap, dst, f); break;
    case VoxelType::uint32: decode_typed<std::uint32_t>(src, n, swap, dst, f); break;
    case VoxelType::int64: decode_typed<std::int64_t>(src, n, swap, dst, f); break;
    case VoxelType::uint64: decode_typed<std::uint64_t>(src, n, swap, dst, f); break;
    case VoxelType::float32: decode_typed<float>(src, n, swap, dst, f); break;
    case VoxelType::float64: decode_typed<double>(src, n, swap, dst, f); break;
  }
}

// Whitespace-separated text samples → dst[i] = f(value as double).
template <class T, class F>
void decode_text(std::string_view text, std::size_t n, T* dst, F f, const std::string& where) {
  std::size_t i = 0;
  std::size_t pos = 0;
  while (pos < text.size()) {
    while (pos < text.size() && (std::isspace(static_cast<unsigned char>(text[pos])) || text[pos] == ',')) ++pos;
    if (pos >= text.size()) break;
    std::size_t end = pos;
    while (end < text.size() && !std::isspace(static_cast<unsigned char>(text[end])) && text[end] != ',') ++end;
    const std::string_view tok = text.substr(pos, end - pos);
    double v = 0.0;
    if (!parse_double(tok, v)) {
      throw InputError(where, "non-numeric text sample " + quote(tok) + " at voxel " + std::to_string(i),
                       "whitespace-separated numbers");
    }
    if (i >= n) {
      throw InputError(where, "more than " + std::to_string(n) + " text samples", "exactly sizes[0]·sizes[1]·sizes[2] samples");
    }
    dst[i++] = f(v);
    pos = end;
  }
  if (i != n) {
    throw InputError(where, "text data ends after " + std::to_string(i) + " samples (truncated)",
                     std::to_string(n) + " samples");
  }
}

// Skips `lines` newline-terminated lines of `data` starting at `pos`.
std::size_t skip_lines(std::string_view data, std::size_t pos, long long lines, const std::string& where) {
  for (long long l = 0; l < lines; ++l) {
    const std::size_t nl = data.find('\n', pos);
    if (nl == std::string_view::npos) {
      throw InputError(where, "the data ends before line skip " + std::to_string(lines) + " is done",
                       "at least that many lines before the data");
    }
    pos = nl + 1;
  }
  return pos;
}

// Loads the voxels described by h: `header_bytes` is the header file's content.
template <class T, class F>
std::vector<T> load_voxels(const Header& h, const std::string& header_bytes, F f) {
  std::string detached;
  std::string data_where = h.file + ": data";
  std::string_view data;
  if (h.data_path.empty()) {
    data = std::string_view(header_bytes).substr(h.data_offset);
  } else {
    data_where = h.data_path + ": data";
    try {
      detached = read_file(h.data_path);
    } catch (const InputError& e) {
      throw InputError(where_field(h.file, h.data_field), "data file '" + h.data_path + "': " + e.found(),
                       "an existing data file beside the header");
    }
    data = detached;
  }
  const std::size_t n = voxel_count_checked(h, where_field(h.file, "sizes"));
  const std::size_t tsize = voxel_size(h.type);
  const std::size_t needed = n * tsize;
  std::vector<T> out(0);

  std::size_t pos = skip_lines(data, 0, h.line_skip, data_where);
  if (h.encoding == Encoding::raw) {
    std::size_t available = data.size() - pos;
    if (h.byte_skip == -1) {
      if (available < needed) {
        throw InputError(data_where, "truncated: " + std::to_string(available) + " bytes of data",
                         std::to_string(needed) + " bytes (sizes × " + std::to_string(tsize) + "-byte type)");
      }
      pos = data.size() - needed;
      available = needed;
    } else {
      const auto skip = static_cast<std::size_t>(h.byte_skip);
      if (skip > available) {
        throw InputError(data_where, "byte skip " + std::to_string(skip) + " is past the end of the data",
                         "a byte skip within the file");
      }
      pos += skip;
      available -= skip;
    }
    if (available < needed) {
      throw InputError(data_where, "truncated: " + std::to_string(available) + " bytes of data",
                       std::to_string(needed) + " bytes (sizes × " + std::to_string(tsize) + "-byte type)");
    }
    if (available > needed) {
      throw InputError(data_where,
                       std::to_string(available) + " bytes of data: header sizes do not match the data",
                       std::to_string(needed) + " bytes (sizes × " + std::to_string(tsize) + "-byte type)");
    }
    out.resize(n);
    const bool swap = h.big_endian != (std::endian::native == std::endian::big);
    decode_binary(h.type, reinterpret_cast<const unsigned char*>(data.data() + pos), n, swap && tsize > 1, out.data(), f);
    return out;
  }
  if (h.encoding == Encoding::zlib) {
    std::string_view compressed = data.substr(pos);
    std::size_t skip_after = 0;
    if (h.skip_after_decompress) {
      if (h.byte_skip < 0) {
        throw InputError(where_field(h.file, "byte skip"), "byte skip -1 with compressed data",
                         "byte skip ≥ 0 (-1 is for raw data only)");
      }
      skip_after = static_cast<std::size_t>(h.byte_skip);
    } else {
      if (h.byte_skip < 0) {
        throw InputError(where_field(h.file, "HeaderSize"), "HeaderSize -1 with compressed data",
                         "HeaderSize ≥ 0 (-1 is for uncompressed data only)");
      }
      const auto skip = static_cast<std::size_t>(h.byte_skip);
      if (skip > compressed.size()) {
        throw InputError(data_where, "HeaderSize " + std::to_string(skip) + " is past the end of the data", "a HeaderSize within the file");
      }
      compressed.remove_prefix(skip);
    }
    if (h.compressed_size) {
      const auto cs = static_cast<std::size_t>(*h.compressed_size);
      if (cs > compressed.size()) {
        throw InputError(data_where, "truncated: " + std::to_string(compressed.size()) + " bytes of compressed data",
                         "CompressedDataSize = " + std::to_string(cs) + " bytes");
      }
      if (cs < compressed.size()) {
        throw InputError(data_where,
                         std::to_string(compressed.size()) + " bytes of compressed data: header does not match the data",
                         "CompressedDataSize = " + std::to_string(cs) + " bytes");
      }
    }
    const std::string raw = inflate_exact(compressed, needed + skip_after, data_where);
    out.resize(n);
    const bool swap = h.big_endian != (std::endian::native == std::endian::big);
    decode_binary(h.type, reinterpret_cast<const unsigned char*>(raw.data() + skip_after), n, swap && tsize > 1, out.data(), f);
    return out;
  }
  // Text: byte skip (NRRD) is not meaningful; skip only lines.
  out.resize(n);
  decode_text(data.substr(pos), n, out.data(), f, data_where);
  return out;
}

// ---------------------------------------------------------------- geometry checks

void check_geometry(Header& h) {
  for (int d = 0; d < 3; ++d) {
    if (!std::isfinite(h.spacing_mm[d]) || h.spacing_mm[d] <= 0.0) {
      throw InputError(h.file + ": spacing", "spacing " + num(h.spacing_mm[d]) + " along axis " + std::to_string(d),
                       "a finite spacing > 0");
    }
    if (!std::isfinite(h.origin_mm[d])) {
      throw InputError(h.file + ": origin", "origin component " + num(h.origin_mm[d]), "finite numbers");
    }
  }
  if (!h.direction.allFinite() || std::abs(h.direction.determinant()) < 1e-6) {
    throw InputError(h.file + ": direction", "a singular or non-finite direction matrix",
                     "three independent axis directions");
  }
}

template <class T>
Image<T> make_image(const Header& h, std::vector<T> voxels) {
  Image<T> img;
  img.geometry.size = h.size;
  img.geometry.spacing = h.spacing_mm * kMmToM;
  img.geometry.origin = h.origin_mm * kMmToM;
  img.geometry.direction = h.direction;
  img.voxels = std::move(voxels);
  return img;
}

// ---------------------------------------------------------------- NRRD reading

struct Field {
  std::string name;   // as written (for messages)
  std::string key;    // lower case, single-spaced
  std::string value;  // trimmed
  int line = 0;
};

std::vector<double> nrrd_numbers(const std::string& file, const Field& f, std::size_t count) {
  const auto toks = split_ws(f.value);
  if (toks.size() != count) {
    throw InputError(where_field(file, f.line, f.name), std::to_string(toks.size()) + " values " + quote(f.value),
                     std::to_string(count) + " numbers");
  }
  std::vector<double> v(count);
  for (std::size_t i = 0; i < count; ++i) {
    if (!parse_double(toks[i], v[i])) {
      throw InputError(where_field(file, f.line, f.name), "non-numeric value " + quote(toks[i]), "a number");
    }
  }
  return v;
}

long long nrrd_int(const std::string& file, const Field& f) {
  long long v = 0;
  if (!parse_int(trim(f.value), v)) {
    throw InputError(where_field(file, f.line, f.name), "non-numeric value " + quote(f.value), "an integer");
  }
  return v;
}

// Parses "(x,y,z)" vectors and "none" entries of a NRRD vector list.
// Returns one optional vector per entry (nullopt for "none").
std::vector<std::optional<Eigen::Vector3d>> nrrd_vectors(const std::string& file, const Field& f) {
  std::vector<std::optional<Eigen::Vector3d>> out;
  const std::string& s = f.value;
  const std::string where = where_field(file, f.line, f.name);
  std::size_t i = 0;
  while (i < s.size()) {
    while (i < s.size() && std::isspace(static_cast<unsigned char>(s[i]))) ++i;
    if (i >= s.size()) break;
    if (s[i] == '(') {
      const std::size_t close = s.find(')', i);
      if (close == std::string::npos) throw InputError(where, "unclosed '(' in " + quote(s), "vectors like (1,0,0)");
      const std::string_view inner(s.data() + i + 1, close - i - 1);
      std::vector<double> comps;
      std::size_t p = 0;
      while (p <= inner.size()) {
        std::size_t comma = inner.find(',', p);
        if (comma == std::string_view::npos) comma = inner.size();
        const std::string_view tok = trim(inner.substr(p, comma - p));
        double v = 0.0;
        if (!parse_double(tok, v)) throw InputError(where, "non-numeric component " + quote(tok), "a number");
        if (!std::isfinite(v)) throw InputError(where, "non-finite component " + quote(tok), "a finite number");
        comps.push_back(v);
        p = comma + 1;
      }
      if (comps.size() != 3) {
        throw InputError(where, std::to_string(comps.size()) + "-component vector " + quote(inner),
                         "3 components (space dimension 3)");
      }
      out.emplace_back(Eigen::Vector3d(comps[0], comps[1], comps[2]));
      i = close + 1;
    } else {
      std::size_t j = i;
      while (j < s.size() && !std::isspace(static_cast<unsigned char>(s[j]))) ++j;
      const std::string tok = lower(std::string_view(s).substr(i, j - i));
      if (tok != "none") throw InputError(where, "entry " + quote(tok), "a vector like (1,0,0) or none");
      out.emplace_back(std::nullopt);
      i = j;
    }
  }
  return out;
}

Header parse_nrrd_header(const std::string& path, const std::string& bytes, bool detached_ext) {
  Header h;
  h.file = path;
  h.skip_after_decompress = true;
  // Magic line.
  std::size_t nl = bytes.find('\n');
  std::string magic(trim(std::string_view(bytes).substr(0, nl == std::string::npos ? std::min<std::size_t>(bytes.size(), 16) : nl)));
  if (magic.size() != 8 || magic.compare(0, 7, "NRRD000") != 0 || magic[7] < '1' || magic[7] > '5') {
    throw InputError(path + ":1: magic", "first line " + quote(magic), "NRRD0001 … NRRD0005");
  }
  std::map<std::string, Field> fields;
  std::size_t pos = (nl == std::string::npos) ? bytes.size() : nl + 1;
  int line_no = 1;
  while (pos < bytes.size()) {
    std::size_t end = bytes.find('\n', pos);
    const std::size_t next = (end == std::string::npos) ? bytes.size() : end + 1;
    if (end == std::string::npos) end = bytes.size();
    std::string_view line(bytes.data() + pos, end - pos);
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    ++line_no;
    pos = next;
    if (line.empty()) {
      break;  // the blank line ends the header; attached data follows
    }
    if (line.front() == '#') continue;
    if (line.find(":=") != std::string_view::npos &&
        (line.find(": ") == std::string_view::npos || line.find(":=") < line.find(": "))) {
      continue;  // key:=value pair, not a field
    }
    const std::size_t colon = line.find(':');
    if (colon == std::string_view::npos) {
      throw InputError(path + ":" + std::to_string(line_no), "line " + quote(line), "'field: value', '# comment' or 'key:=value'");
    }
    Field f;
    f.name = std::string(trim(line.substr(0, colon)));
    f.key = lower(collapse_ws(f.name));
    f.value = std::string(trim(line.substr(colon + 1)));
    f.line = line_no;
    if (f.key == "datafile") f.key = "data file";
    if (f.key == "centerings") f.key = "centers";
    if (fields.count(f.key)) {
      throw InputError(where_field(path, line_no, f.name), "the field appears twice (first on line " +
                                                                std::to_string(fields[f.key].line) + ")",
                       "each field once");
    }
    fields[f.key] = f;
  }
  h.data_offset = pos;

  const auto require = [&](const char* key) -> const Field& {
    const auto it = fields.find(key);
    if (it == fields.end()) throw InputError(where_field(path, key), "missing required field", "a '" + std::string(key) + ":' line");
    return it->second;
  };
  const auto find = [&](const char* key) -> const Field* {
    const auto it = fields.find(key);
    return it == fields.end() ? nullptr : &it->second;
  };

  // dimension first: a 2-D or 4-D file gets a clear message before anything else.
  {
    const Field& f = require("dimension");
    const long long dim = nrrd_int(path, f);
    if (dim != 3) {
      throw InputError(where_field(path, f.line, f.name), "dimension " + std::to_string(dim),
                       "3 (a single-component 3-D volume; 2-D images and 4-D/multi-component volumes are not supported)");
    }
  }
  {
    const Field& f = require("type");
    const auto t = nrrd_type_from_name(f.value);
    if (!t) {
      throw InputError(where_field(path, f.line, f.name), "type " + quote(f.value),
                       "a scalar type (int8/uint8/int16/uint16/int32/uint32/int64/uint64/float/double or a teem spelling)");
    }
    h.type = *t;
  }
  {
    const Field& f = require("sizes");
    const auto toks = split_ws(f.value);
    if (toks.size() != 3) throw InputError(where_field(path, f.line, f.name), std::to_string(toks.size()) + " sizes " + quote(f.value), "3 sizes");
    for (int d = 0; d < 3; ++d) {
      long long s = 0;
      if (!parse_int(toks[static_cast<std::size_t>(d)], s)) {
        throw InputError(where_field(path, f.line, f.name), "non-numeric size " + quote(toks[static_cast<std::size_t>(d)]), "a positive integer");
      }
      if (s <= 0 || s > std::numeric_limits<int>::max()) {
        throw InputError(where_field(path, f.line, f.name), "size " + std::to_string(s), "a positive integer (< 2^31)");
      }
      h.size[static_cast<std::size_t>(d)] = static_cast<int>(s);
    }
  }
  {
    const Field& f = require("encoding");
    const std::string e = lower(f.value);
    if (e == "raw") h.encoding = Encoding::raw;
    else if (e == "gzip" || e == "gz") h.encoding = Encoding::zlib;
    else if (e == "text" || e == "txt" || e == "ascii") h.encoding = Encoding::text;
    else throw InputError(where_field(path, f.line, f.name), "unsupported encoding " + quote(f.value), "raw, gzip (gz) or text (txt, ascii)");
  }
  if (const Field* f = find("endian")) {
    const std::string e = lower(f->value);
    if (e == "little") h.big_endian = false;
    else if (e == "big") h.big_endian = true;
    else throw InputError(where_field(path, f->line, f->name), "endian " + quote(f->value), "little or big");
  } else if (voxel_size(h.type) > 1 && h.encoding != Encoding::text) {
    throw InputError(where_field(path, "endian"), "missing required field for a " + std::to_string(voxel_size(h.type)) + "-byte type",
                     "'endian: little' or 'endian: big'");
  }
  // Space: flip from the file's frame to LPS.
  Eigen::Vector3d flip(1.0, 1.0, 1.0);
  if (const Field* f = find("space")) {
    const std::string s = lower(f->value);
    if (s == "left-posterior-superior" || s == "lps") flip = {1.0, 1.0, 1.0};
    else if (s == "right-anterior-superior" || s == "ras") flip = {-1.0, -1.0, 1.0};
    else if (s == "left-anterior-superior" || s == "las") flip = {1.0, -1.0, 1.0};
    else {
      throw InputError(where_field(path, f->line, f->name), "space " + quote(f->value),
                       "left-posterior-superior (LPS), right-anterior-superior (RAS) or left-anterior-superior (LAS)");
    }
    if (find("space dimension")) {
      throw InputError(where_field(path, find("space dimension")->line, "space dimension"), "both 'space' and 'space dimension'", "only one of them");
    }
  } else if (const Field* f = find("space dimension")) {
    if (nrrd_int(path, *f) != 3) throw InputError(where_field(path, f->line, f->name), "space dimension " + f->value, "3");
  }
  if (const Field* f = find("space units")) {
    std::string v = f->value;
    std::vector<std::string> units;
    std::size_t p = 0;
    while ((p = v.find('"', p)) != std::string::npos) {
      const std::size_t q = v.find('"', p + 1);
      if (q == std::string::npos) throw InputError(where_field(path, f->line, f->name), "unclosed quote in " + quote(v), "\"mm\" \"mm\" \"mm\"");
      units.push_back(lower(trim(std::string_view(v).substr(p + 1, q - p - 1))));
      p = q + 1;
    }
    if (units.size() != 3) throw InputError(where_field(path, f->line, f->name), quote(v), "three quoted units, \"mm\" \"mm\" \"mm\"");
    for (const auto& u : units) {
      if (u != "mm" && !u.empty()) throw InputError(where_field(path, f->line, f->name), "unit " + quote(u), "\"mm\" (millimetres)");
    }
  }
  if (const Field* f = find("space directions")) {
    const auto vecs = nrrd_vectors(path, *f);
    if (vecs.size() != 3) {
      throw InputError(where_field(path, f->line, f->name), std::to_string(vecs.size()) + " entries", "3 vectors, one per axis");
    }
    for (int d = 0; d < 3; ++d) {
      if (!vecs[static_cast<std::size_t>(d)]) {
        throw InputError(where_field(path, f->line, f->name), "'none' for axis " + std::to_string(d),
                         "a direction vector for every axis of a 3-D volume");
      }
      const Eigen::Vector3d v = vecs[static_cast<std::size_t>(d)]->cwiseProduct(flip);
      const double len = v.norm();
      if (!(len > 0.0) || !std::isfinite(len)) {
        throw InputError(where_field(path, f->line, f->name), "zero-length vector for axis " + std::to_string(d),
                         "a non-zero direction vector (its length is the spacing)");
      }
      h.spacing_mm[d] = len;
      h.direction.col(d) = v / len;
    }
  } else if (const Field* f = find("spacings")) {
    const auto v = nrrd_numbers(path, *f, 3);
    for (int d = 0; d < 3; ++d) {
      const double s = v[static_cast<std::size_t>(d)];
      if (!std::isfinite(s) || s <= 0.0) {
        throw InputError(where_field(path, f->line, f->name), "spacing " + num(s) + " for axis " + std::to_string(d), "a finite spacing > 0");
      }
      h.spacing_mm[d] = s;
    }
    // Axis-aligned grid; in a RAS/LAS space the axes still point along the space's +x,+y,+z.
    h.direction = flip.asDiagonal();
  } else {
    h.direction = flip.asDiagonal();
  }
  if (const Field* f = find("space origin")) {
    const auto vecs = nrrd_vectors(path, *f);
    if (vecs.size() != 1 || !vecs[0]) throw InputError(where_field(path, f->line, f->name), quote(f->value), "one vector like (0,0,0)");
    h.origin_mm = vecs[0]->cwiseProduct(flip);
  }
  if (const Field* f = find("kinds")) {
    const auto toks = split_ws(f->value);
    if (toks.size() != 3) throw InputError(where_field(path, f->line, f->name), std::to_string(toks.size()) + " kinds", "3 kinds");
    for (auto t : toks) {
      const std::string k = lower(t);
      if (k != "domain" && k != "space" && k != "none" && k != "???") {
        throw InputError(where_field(path, f->line, f->name), "kind " + quote(t), "domain, space, none or ??? (a scalar 3-D volume)");
      }
    }
  }
  if (const Field* f = find("byte skip")) {
    h.byte_skip = nrrd_int(path, *f);
    if (h.byte_skip < -1) throw InputError(where_field(path, f->line, f->name), "byte skip " + f->value, "-1 or a byte count ≥ 0");
    if (h.byte_skip == -1 && h.encoding != Encoding::raw) {
      throw InputError(where_field(path, f->line, f->name), "byte skip -1 with encoding " + require("encoding").value, "byte skip -1 only with raw encoding");
    }
  }
  if (const Field* f = find("line skip")) {
    h.line_skip = nrrd_int(path, *f);
    if (h.line_skip < 0) throw InputError(where_field(path, f->line, f->name), "line skip " + f->value, "a line count ≥ 0");
  }
  if (const Field* f = find("data file")) {
    const std::string& v = f->value;
    const auto toks = split_ws(v);
    if (lower(v) == "list" || toks.empty() || (v.find('%') != std::string::npos && toks.size() > 1)) {
      throw InputError(where_field(path, f->line, f->name), "multi-file data " + quote(v), "a single data file name");
    }
    fs::path p(v);
    if (p.is_relative()) p = fs::path(path).parent_path() / p;
    h.data_path = p.string();
    h.data_field = f->name;
  } else if (detached_ext) {
    throw InputError(where_field(path, "data file"), "missing required field in a detached header (.nhdr)",
                     "'data file: <name>'");
  }
  check_geometry(h);
  return h;
}

// ---------------------------------------------------------------- MetaImage reading

bool met_bool(const std::string& file, const Field& f) {
  const std::string v = lower(f.value);
  if (v == "true" || v == "1" || v == "yes") return true;
  if (v == "false" || v == "0" || v == "no") return false;
  throw InputError(where_field(file, f.line, f.name), "value " + quote(f.value), "True or False");
}

Header parse_mha_header(const std::string& path, const std::string& bytes) {
  Header h;
  h.file = path;
  h.skip_after_decompress = false;
  std::map<std::string, Field> fields;
  std::size_t pos = 0;
  int line_no = 0;
  bool data_field_seen = false;
  while (pos < bytes.size()) {
    std::size_t end = bytes.find('\n', pos);
    const std::size_t next = (end == std::string::npos) ? bytes.size() : end + 1;
    if (end == std::string::npos) end = bytes.size();
    std::string_view line(bytes.data() + pos, end - pos);
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    ++line_no;
    pos = next;
    if (trim(line).empty()) continue;
    const std::size_t eq = line.find('=');
    if (eq == std::string_view::npos) {
      throw InputError(path + ":" + std::to_string(line_no), "line " + quote(line),
                       "'Key = Value' header lines ending with ElementDataFile");
    }
    Field f;
    f.name = std::string(trim(line.substr(0, eq)));
    f.key = lower(f.name);
    f.value = std::string(trim(line.substr(eq + 1)));
    f.line = line_no;
    if (f.key == "origin" || f.key == "position") f.key = "offset";
    if (f.key == "rotation" || f.key == "orientation") f.key = "transformmatrix";
    if (f.key == "elementbyteordermsb") f.key = "binarydatabyteordermsb";
    if (fields.count(f.key)) {
      throw InputError(where_field(path, line_no, f.name),
                       "the field appears twice (first as '" + fields[f.key].name + "' on line " + std::to_string(fields[f.key].line) + ")",
                       "each field once");
    }
    fields[f.key] = f;
    if (f.key == "elementdatafile") {
      data_field_seen = true;
      break;  // ElementDataFile is the last header field; LOCAL data follows
    }
  }
  h.data_offset = pos;
  if (!data_field_seen) {
    throw InputError(where_field(path, "ElementDataFile"), "missing required field (the header's last line)",
                     "'ElementDataFile = LOCAL' or a data file name");
  }
  const auto require = [&](const char* key, const char* name) -> const Field& {
    const auto it = fields.find(key);
    if (it == fields.end()) throw InputError(where_field(path, name), "missing required field", "a '" + std::string(name) + " = ...' line");
    return it->second;
  };
  const auto find = [&](const char* key) -> const Field* {
    const auto it = fields.find(key);
    return it == fields.end() ? nullptr : &it->second;
  };
  const auto numbers = [&](const Field& f, std::size_t count) { return nrrd_numbers(path, f, count); };

  if (const Field* f = find("objecttype")) {
    if (lower(f->value) != "image") throw InputError(where_field(path, f->line, f->name), "ObjectType " + quote(f->value), "Image");
  }
  {
    const Field& f = require("ndims", "NDims");
    const long long nd = nrrd_int(path, f);
    if (nd != 3) {
      throw InputError(where_field(path, f.line, f.name), "NDims " + std::to_string(nd),
                       "3 (a single-component 3-D volume; 2-D and 4-D images are not supported)");
    }
  }
  {
    const Field& f = require("dimsize", "DimSize");
    const auto toks = split_ws(f.value);
    if (toks.size() != 3) throw InputError(where_field(path, f.line, f.name), std::to_string(toks.size()) + " sizes " + quote(f.value), "3 sizes");
    for (int d = 0; d < 3; ++d) {
      long long s = 0;
      if (!parse_int(toks[static_cast<std::size_t>(d)], s)) {
        throw InputError(where_field(path, f.line, f.name), "non-numeric size " + quote(toks[static_cast<std::size_t>(d)]), "a positive integer");
      }
      if (s <= 0 || s > std::numeric_limits<int>::max()) {
        throw InputError(where_field(path, f.line, f.name), "size " + std::to_string(s), "a positive integer (< 2^31)");
      }
      h.size[static_cast<std::size_t>(d)] = static_cast<int>(s);
    }
  }
  {
    const Field& f = require("elementtype", "ElementType");
    const auto t = met_type_from_name(f.value);
    if (!t) {
      throw InputError(where_field(path, f.line, f.name), "ElementType " + quote(f.value),
                       "MET_CHAR, MET_UCHAR, MET_SHORT, MET_USHORT, MET_INT, MET_UINT, MET_LONG, MET_ULONG, MET_LONG_LONG, "
                       "MET_ULONG_LONG, MET_FLOAT or MET_DOUBLE");
    }
    h.type = *t;
  }
  if (const Field* f = find("elementnumberofchannels")) {
    if (nrrd_int(path, *f) != 1) throw InputError(where_field(path, f->line, f->name), "channels " + f->value, "1 (scalar voxels)");
  }
  if (const Field* f = find("elementspacing")) {
    const auto v = numbers(*f, 3);
    for (int d = 0; d < 3; ++d) {
      const double s = v[static_cast<std::size_t>(d)];
      if (!std::isfinite(s) || s <= 0.0) {
        throw InputError(where_field(path, f->line, f->name), "spacing " + num(s) + " for axis " + std::to_string(d), "a finite spacing > 0");
      }
      h.spacing_mm[d] = s;
    }
  }
  if (const Field* f = find("offset")) {
    const auto v = numbers(*f, 3);
    for (int d = 0; d < 3; ++d) {
      if (!std::isfinite(v[static_cast<std::size_t>(d)])) {
        throw InputError(where_field(path, f->line, f->name), "non-finite offset " + quote(f->value), "finite numbers");
      }
      h.origin_mm[d] = v[static_cast<std::size_t>(d)];
    }
  }
  if (const Field* f = find("transformmatrix")) {
    const auto v = numbers(*f, 9);
    // ITK MetaImageIO: row r of the file's matrix is the direction of axis r.
    for (int r = 0; r < 3; ++r) {
      Eigen::Vector3d axis(v[static_cast<std::size_t>(3 * r)], v[static_cast<std::size_t>(3 * r + 1)],
                           v[static_cast<std::size_t>(3 * r + 2)]);
      const double len = axis.norm();
      if (!std::isfinite(len) || std::abs(len - 1.0) > 1e-3) {
        throw InputError(where_field(path, f->line, f->name), "axis " + std::to_string(r) + " has length " + num(len),
                         "unit direction cosines (rows of a rotation matrix)");
      }
      h.direction.col(r) = axis / len;
    }
  }
  if (const Field* f = find("anatomicalorientation")) {
    const std::string v = lower(f->value);
    bool ok = v.size() == 3;
    int seen[3] = {0, 0, 0};
    for (char c : v) {
      if (c == 'r' || c == 'l') ++seen[0];
      else if (c == 'a' || c == 'p') ++seen[1];
      else if (c == 's' || c == 'i') ++seen[2];
      else if (c != '?') ok = false;
    }
    if (!ok || seen[0] > 1 || seen[1] > 1 || seen[2] > 1) {
      throw InputError(where_field(path, f->line, f->name), "AnatomicalOrientation " + quote(f->value),
                       "three letters, one of R/L, A/P and S/I each (e.g. RAI, ITK's identity in LPS)");
    }
  }
  if (const Field* f = find("distanceunits")) {
    const std::string u = lower(f->value);
    if (u != "mm" && u != "unknown" && !u.empty()) {
      throw InputError(where_field(path, f->line, f->name), "DistanceUnits " + quote(f->value), "mm (millimetres)");
    }
  }
  bool binary = false;  // MetaIO's default
  bool compressed = false;
  if (const Field* f = find("compresseddata")) compressed = met_bool(path, *f);
  if (const Field* f = find("binarydata")) binary = met_bool(path, *f);
  else binary = compressed;
  if (compressed && !binary) {
    throw InputError(where_field(path, "CompressedData"), "CompressedData = True with BinaryData = False", "compressed binary data");
  }
  h.encoding = compressed ? Encoding::zlib : (binary ? Encoding::raw : Encoding::text);
  if (const Field* f = find("binarydatabyteordermsb")) h.big_endian = met_bool(path, *f);
  if (const Field* f = find("compresseddatasize")) {
    const long long cs = nrrd_int(path, *f);
    if (cs < 0) throw InputError(where_field(path, f->line, f->name), "CompressedDataSize " + f->value, "a byte count ≥ 0");
    if (compressed) h.compressed_size = cs;
  }
  if (const Field* f = find("headersize")) {
    h.byte_skip = nrrd_int(path, *f);
    if (h.byte_skip < -1) throw InputError(where_field(path, f->line, f->name), "HeaderSize " + f->value, "-1 or a byte count ≥ 0");
    if (h.byte_skip == -1 && h.encoding != Encoding::raw) {
      throw InputError(where_field(path, f->line, f->name), "HeaderSize -1 with compressed or text data", "HeaderSize -1 only for raw binary data");
    }
  }
  {
    const Field& f = fields.at("elementdatafile");
    const std::string& v = f.value;
    const auto toks = split_ws(v);
    const std::string lv = lower(v);
    if (lv == "local") {
      h.data_path.clear();
    } else if (lv.rfind("list", 0) == 0 || toks.empty() || (v.find('%') != std::string::npos && toks.size() > 1)) {
      throw InputError(where_field(path, f.line, f.name), "multi-file data " + quote(v), "LOCAL or a single data file name");
    } else {
      fs::path p(v);
      if (p.is_relative()) p = fs::path(path).parent_path() / p;
      h.data_path = p.string();
      h.data_field = f.name;
    }
  }
  check_geometry(h);
  return h;
}

// ---------------------------------------------------------------- dispatch

enum class Format { nrrd, nhdr, mha, mhd };

Format format_of(const std::string& path) {
  const std::string ext = lower(fs::path(path).extension().string());
  if (ext == ".nrrd") return Format::nrrd;
  if (ext == ".nhdr") return Format::nhdr;
  if (ext == ".mha") return Format::mha;
  if (ext == ".mhd") return Format::mhd;
  throw InputError(path, "extension " + quote(ext.empty() ? std::string("(none)") : ext), ".nrrd, .nhdr, .mha or .mhd");
}

template <class T, class F>
Image<T> read_image(const std::string& path, F f) {
  const Format fmt = format_of(path);
  const std::string bytes = read_file(path);
  const Header h = (fmt == Format::nrrd || fmt == Format::nhdr) ? parse_nrrd_header(path, bytes, fmt == Format::nhdr)
                                                                 : parse_mha_header(path, bytes);
  return make_image<T>(h, load_voxels<T>(h, bytes, f));
}

// ---------------------------------------------------------------- writing

template <class S>
void store_scalar(std::string& out, std::size_t index, S v) {
  std::memcpy(out.data() + index * sizeof(S), &v, sizeof(S));
}

std::string voxel_where(const std::string& path, const ImageGeometry& g, std::size_t idx) {
  const auto nx = static_cast<std::size_t>(g.size[0]);
  const auto ny = static_cast<std::size_t>(g.size[1]);
  return path + ": voxel (" + std::to_string(idx % nx) + "," + std::to_string((idx / nx) % ny) + "," +
         std::to_string(idx / (nx * ny)) + ")";
}

// Integer target: round half away from zero, reject NaN and out-of-range values.
template <class S, class V>
void encode_integer(const std::vector<V>& voxels, std::string& out, const std::string& path, const ImageGeometry& g) {
  constexpr double lo = static_cast<double>(std::numeric_limits<S>::min());
  constexpr double hi = static_cast<double>(std::numeric_limits<S>::max());
  for (std::size_t i = 0; i < voxels.size(); ++i) {
    const double r = std::round(static_cast<double>(voxels[i]));
    if (!(r >= lo && r <= hi)) {
      throw InputError(voxel_where(path, g, i), "value " + num(static_cast<double>(voxels[i])) + " does not fit the voxel type",
                       "values in [" + num(lo) + ", " + num(hi) + "] (or a wider voxel type)");
    }
    // For 64-bit types hi rounds up to 2^63 / 2^64 as a double: exclude it.
    if (sizeof(S) == 8 && r >= hi) {
      throw InputError(voxel_where(path, g, i), "value " + num(r) + " does not fit the voxel type", "values below 2^63 (2^64 unsigned)");
    }
    store_scalar<S>(out, i, static_cast<S>(r));
  }
}

template <class V>
std::string encode_voxels(const std::vector<V>& voxels, VoxelType type, const std::string& path, const ImageGeometry& g) {
  std::string out(voxels.size() * voxel_size(type), '\0');
  switch (type) {
    case VoxelType::int8: encode_integer<std::int8_t>(voxels, out, path, g); break;
    case VoxelType::uint8: encode_integer<std::uint8_t>(voxels, out, path, g); break;
    case VoxelType::int16: encode_integer<std::int16_t>(voxels, out, path, g); break;
    case VoxelType::uint16: encode_integer<std::uint16_t>(voxels, out, path, g); break;
    case VoxelType::int32: encode_integer<std::int32_t>(voxels, out, path, g); break;
    case VoxelType::uint32: encode_integer<std::uint32_t>(voxels, out, path, g); break;
    case VoxelType::int64: encode_integer<std::int64_t>(voxels, out, path, g); break;
    case VoxelType::uint64: encode_integer<std::uint64_t>(voxels, out, path, g); break;
    case VoxelType::float32:
      for (std::size_t i = 0; i < voxels.size(); ++i) store_scalar<float>(out, i, static_cast<float>(voxels[i]));
      break;
    case VoxelType::float64:
      for (std::size_t i = 0; i < voxels.size(); ++i) store_scalar<double>(out, i, static_cast<double>(voxels[i]));
      break;
  }
  return out;
}

void check_write_geometry(const ImageGeometry& g, std::size_t voxel_values, const std::string& path) {
  const std::string where = path + ": volume geometry";
  for (int d = 0; d < 3; ++d) {
    if (g.size[static_cast<std::size_t>(d)] <= 0) {
      throw InputError(where, "size " + std::to_string(g.size[static_cast<std::size_t>(d)]) + " along axis " + std::to_string(d), "sizes > 0");
    }
    if (!std::isfinite(g.spacing[d]) || g.spacing[d] <= 0.0) {
      throw InputError(where, "spacing " + num(g.spacing[d]) + " along axis " + std::to_string(d), "a finite spacing > 0");
    }
    if (!std::isfinite(g.origin[d])) throw InputError(where, "non-finite origin", "a finite origin");
  }
  if (!g.direction.allFinite() || std::abs(g.direction.determinant()) < 1e-6) {
    throw InputError(where, "a singular or non-finite direction matrix", "three independent unit axis directions");
  }
  if (voxel_values != g.voxel_count()) {
    throw InputError(where, std::to_string(voxel_values) + " voxel values",
                     std::to_string(g.voxel_count()) + " (size[0]·size[1]·size[2])");
  }
}

std::string vec_paren(const Eigen::Vector3d& v) { return "(" + num(v[0]) + "," + num(v[1]) + "," + num(v[2]) + ")"; }

const char* native_endian_nrrd() { return std::endian::native == std::endian::big ? "big" : "little"; }

std::string nrrd_header(const ImageGeometry& g, VoxelType type, bool compress, const std::string& data_file) {
  std::string s;
  s += "NRRD0004\n";
  s += "# Complete NRRD file format specification at:\n";
  s += "# http://teem.sourceforge.net/nrrd/format.html\n";
  s += "# Written by endotrainer; space units mm.\n";
  s += std::string("type: ") + nrrd_type_name(type) + "\n";
  s += "dimension: 3\n";
  s += "space: left-posterior-superior\n";
  s += "sizes: " + std::to_string(g.size[0]) + " " + std::to_string(g.size[1]) + " " + std::to_string(g.size[2]) + "\n";
  s += "space directions:";
  for (int d = 0; d < 3; ++d) s += " " + vec_paren(g.direction.col(d) * (g.spacing[d] * kMToMm));
  s += "\n";
  s += "kinds: domain domain domain\n";
  s += std::string("endian: ") + native_endian_nrrd() + "\n";
  s += std::string("encoding: ") + (compress ? "gzip" : "raw") + "\n";
  s += "space origin: " + vec_paren(g.origin * kMToMm) + "\n";
  if (!data_file.empty()) s += "data file: " + data_file + "\n";
  s += "\n";
  return s;
}

// ITK-style AnatomicalOrientation letters for a direction matrix in LPS:
// each letter names the side an axis comes from ("RAI" for the identity).
std::string anatomical_orientation(const Eigen::Matrix3d& d) {
  std::string out = "???";
  bool used[3] = {false, false, false};
  // Assign the most dominant components first so each space axis is used once.
  for (int round = 0; round < 3; ++round) {
    int best_axis = -1;
    int best_comp = -1;
    double best = -1.0;
    for (int a = 0; a < 3; ++a) {
      if (out[static_cast<std::size_t>(a)] != '?') continue;
      for (int c = 0; c < 3; ++c) {
        if (used[c]) continue;
        if (std::abs(d(c, a)) > best) {
          best = std::abs(d(c, a));
          best_axis = a;
          best_comp = c;
        }
      }
    }
    const bool positive = d(best_comp, best_axis) > 0.0;
    static const char from_pos[3] = {'R', 'A', 'I'};  // axis pointing to +L, +P, +S comes from R, A, I
    static const char from_neg[3] = {'L', 'P', 'S'};
    out[static_cast<std::size_t>(best_axis)] = positive ? from_pos[best_comp] : from_neg[best_comp];
    used[best_comp] = true;
  }
  return out;
}

std::string mha_header(const ImageGeometry& g, VoxelType type, bool compress, std::size_t compressed_size,
                       const std::string& data_file) {
  const Eigen::Vector3d o = g.origin * kMToMm;
  const Eigen::Vector3d sp = g.spacing * kMToMm;
  std::string s;
  s += "ObjectType = Image\n";
  s += "NDims = 3\n";
  s += "BinaryData = True\n";
  s += std::string("BinaryDataByteOrderMSB = ") + (std::endian::native == std::endian::big ? "True" : "False") + "\n";
  s += std::string("CompressedData = ") + (compress ? "True" : "False") + "\n";
  if (compress) s += "CompressedDataSize = " + std::to_string(compressed_size) + "\n";
  // ITK convention: row r = direction of image axis r (the columns of D).
  s += "TransformMatrix =";
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) s += " " + num(g.direction(c, r));
  s += "\n";
  s += "Offset = " + num(o[0]) + " " + num(o[1]) + " " + num(o[2]) + "\n";
  s += "CenterOfRotation = 0 0 0\n";
  s += "AnatomicalOrientation = " + anatomical_orientation(g.direction) + "\n";
  s += "ElementSpacing = " + num(sp[0]) + " " + num(sp[1]) + " " + num(sp[2]) + "\n";
  s += "DimSize = " + std::to_string(g.size[0]) + " " + std::to_string(g.size[1]) + " " + std::to_string(g.size[2]) + "\n";
  s += std::string("ElementType = ") + met_type_name(type) + "\n";
  s += "ElementDataFile = " + (data_file.empty() ? std::string("LOCAL") : data_file) + "\n";
  return s;
}

// Writes a header and, for detached formats, its data file beside it. The data
// file is written first; if the header then fails, the data file is removed.
template <class V>
void write_image(const ImageGeometry& g, const std::vector<V>& voxels, const std::string& path, VoxelType type,
                 bool compress) {
  const Format fmt = format_of(path);
  check_write_geometry(g, voxels.size(), path);
  const std::string raw = encode_voxels(voxels, type, path, g);
  const bool nrrd = fmt == Format::nrrd || fmt == Format::nhdr;
  const std::string data = compress ? deflate_all(raw, /*gzip_wrapper=*/nrrd, path) : raw;
  const bool detached = fmt == Format::nhdr || fmt == Format::mhd;
  std::string data_name;
  if (detached) {
    const std::string stem = fs::path(path).stem().string();
    data_name = stem + (nrrd ? (compress ? ".raw.gz" : ".raw") : (compress ? ".zraw" : ".raw"));
  }
  const std::string header = nrrd ? nrrd_header(g, type, compress, data_name)
                                  : mha_header(g, type, compress, data.size(), data_name);
  if (!detached) {
    std::string whole;
    whole.reserve(header.size() + data.size());
    whole += header;
    whole += data;
    write_file_atomic(path, whole);
    return;
  }
  const std::string data_path = (fs::path(path).parent_path() / data_name).string();
  write_file_atomic(data_path, data);
  try {
    write_file_atomic(path, header);
  } catch (...) {
    std::error_code ec;
    fs::remove(data_path, ec);
    throw;
  }
}

}  // namespace

Volume read_volume(const std::string& path) {
  return read_image<float>(path, [](auto v) { return static_cast<float>(v); });
}

Mask read_mask(const std::string& path) {
  return read_image<std::uint8_t>(path, [](auto v) { return static_cast<std::uint8_t>(v > 0 ? 1 : 0); });
}

void write_volume(const Volume& volume, const std::string& path, const VolumeWriteOptions& options) {
  write_image(volume.geometry, volume.voxels, path, options.voxel_type, options.compress);
}

void write_mask(const Mask& mask, const std::string& path, bool compress) {
  write_image(mask.geometry, mask.voxels, path, VoxelType::uint8, compress);
}

}  // namespace endo::anatomy
