// Files, PPM frames and .npy arrays for the host tools.
#include <sys/stat.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <sstream>

#include "nn/tools/tools.hpp"

namespace canopy::nn::tools {

bool read_file(const std::string& path, AlignedBytes& out, std::string& error) {
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (f == nullptr) {
    error = "cannot open '" + path + "': " + std::strerror(errno);
    return false;
  }
  // fopen() succeeds on a directory, whose ftell() is meaningless (LONG_MAX on ext4): only a
  // regular file has a size to read.
  struct stat st{};
  if (::fstat(::fileno(f), &st) != 0 || !S_ISREG(st.st_mode)) {
    std::fclose(f);
    error = "cannot read '" + path + "': " + (S_ISDIR(st.st_mode) ? "it is a directory" : "not a regular file");
    return false;
  }
  const off_t n = st.st_size;
  AlignedBytes buf(static_cast<std::size_t>(n));
  const std::size_t got = n > 0 ? std::fread(buf.data(), 1, static_cast<std::size_t>(n), f) : 0;
  std::fclose(f);
  if (got != static_cast<std::size_t>(n)) {
    error = "short read on '" + path + "'";
    return false;
  }
  out = std::move(buf);
  return true;
}

bool write_file(const std::string& path, std::span<const std::byte> bytes, std::string& error) {
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (f == nullptr) {
    error = "cannot create '" + path + "': " + std::strerror(errno);
    return false;
  }
  const std::size_t put = bytes.empty() ? 0 : std::fwrite(bytes.data(), 1, bytes.size(), f);
  const bool ok = std::fclose(f) == 0 && put == bytes.size();
  if (!ok) error = "cannot write '" + path + "'";
  return ok;
}

namespace {
constexpr int kMaxPpmSide = 16384;
constexpr int kPpmMaxval = 255;

// Skips whitespace and '#' comments; reads a decimal field. false if none.
bool ppm_field(std::span<const std::byte> b, std::size_t& at, long& v) {
  while (at < b.size()) {
    const char c = static_cast<char>(b[at]);
    if (c == '#') {
      while (at < b.size() && static_cast<char>(b[at]) != '\n') ++at;
    } else if (c == ' ' || c == '\t' || c == '\n' || c == '\r') {
      ++at;
    } else {
      break;
    }
  }
  std::size_t start = at;
  v = 0;
  while (at < b.size() && static_cast<char>(b[at]) >= '0' && static_cast<char>(b[at]) <= '9' &&
         at - start < 9) {
    v = v * 10 + (static_cast<char>(b[at]) - '0');
    ++at;
  }
  return at > start;
}
}  // namespace

bool parse_ppm(std::span<const std::byte> b, Image& out, std::string& error, int expect_h,
               int expect_w) {
  if (b.size() < 2 || static_cast<char>(b[0]) != 'P' || static_cast<char>(b[1]) != '6') {
    std::string got;
    for (std::size_t i = 0; i < b.size() && i < 2; ++i) {
      const char c = static_cast<char>(b[i]);
      got += (c >= 32 && c < 127) ? c : '?';
    }
    error = "bad PPM magic '" + got + "': expected 'P6' (binary RGB PPM)";
    return false;
  }
  std::size_t at = 2;
  long w = 0;
  long h = 0;
  long maxval = 0;
  if (!ppm_field(b, at, w) || w <= 0 || w > kMaxPpmSide) {
    error = "bad PPM width (need 1.." + std::to_string(kMaxPpmSide) + ")";
    return false;
  }
  if (!ppm_field(b, at, h) || h <= 0 || h > kMaxPpmSide) {
    error = "bad PPM height (need 1.." + std::to_string(kMaxPpmSide) + ")";
    return false;
  }
  if (!ppm_field(b, at, maxval)) {
    error = "bad PPM maxval: missing";
    return false;
  }
  if (maxval != kPpmMaxval) {
    error = "unsupported PPM maxval " + std::to_string(maxval) + ": need 255 (8-bit)";
    return false;
  }
  if (at >= b.size()) {
    error = "truncated PPM: no pixel data";
    return false;
  }
  ++at;  // the single whitespace byte after maxval
  const std::size_t need = static_cast<std::size_t>(w) * static_cast<std::size_t>(h) * 3u;
  const std::size_t have = b.size() - at;
  if (have < need) {
    error = "truncated PPM pixel data: " + std::to_string(w) + "x" + std::to_string(h) +
            " needs " + std::to_string(need) + " bytes, file has " + std::to_string(have);
    return false;
  }
  if (have > need) {
    error = "PPM has " + std::to_string(have - need) + " trailing bytes after the pixel data";
    return false;
  }
  if ((expect_h > 0 && h != expect_h) || (expect_w > 0 && w != expect_w)) {
    error = "PPM is " + std::to_string(w) + "x" + std::to_string(h) + ", the model needs " +
            std::to_string(expect_w) + "x" + std::to_string(expect_h);
    return false;
  }
  out.h = static_cast<int>(h);
  out.w = static_cast<int>(w);
  out.bgr.resize(need);
  for (std::size_t i = 0; i < need; i += 3) {  // RGB -> BGR
    out.bgr[i] = static_cast<uint8_t>(b[at + i + 2]);
    out.bgr[i + 1] = static_cast<uint8_t>(b[at + i + 1]);
    out.bgr[i + 2] = static_cast<uint8_t>(b[at + i]);
  }
  return true;
}

bool read_ppm(const std::string& path, Image& out, std::string& error, int expect_h,
              int expect_w) {
  AlignedBytes bytes;
  if (!read_file(path, bytes, error)) return false;
  if (!parse_ppm(bytes.span(), out, error, expect_h, expect_w)) {
    error = "'" + path + "': " + error;
    return false;
  }
  return true;
}

std::vector<std::byte> encode_ppm(const Image& img) {
  const std::string header = "P6\n" + std::to_string(img.w) + " " + std::to_string(img.h) + "\n255\n";
  std::vector<std::byte> out(header.size() + img.bgr.size());
  std::memcpy(out.data(), header.data(), header.size());
  for (std::size_t i = 0; i + 2 < img.bgr.size(); i += 3) {
    out[header.size() + i] = static_cast<std::byte>(img.bgr[i + 2]);
    out[header.size() + i + 1] = static_cast<std::byte>(img.bgr[i + 1]);
    out[header.size() + i + 2] = static_cast<std::byte>(img.bgr[i]);
  }
  return out;
}

std::vector<std::byte> encode_npy(const void* data, std::size_t elem_bytes, const char* dtype,
                                  std::span<const std::size_t> shape) {
  std::string dict = std::string("{'descr': '") + dtype + "', 'fortran_order': False, 'shape': (";
  std::size_t count = 1;
  for (std::size_t i = 0; i < shape.size(); ++i) {
    dict += std::to_string(shape[i]) + (shape.size() == 1 ? "," : (i + 1 < shape.size() ? ", " : ""));
    count *= shape[i];
  }
  dict += "), }";
  // magic(6) + version(2) + len(2) + dict + padding + '\n' must be a multiple of 64.
  const std::size_t base = 10 + dict.size() + 1;
  dict.append((64 - base % 64) % 64, ' ');
  dict += '\n';
  std::vector<std::byte> out(10 + dict.size() + count * elem_bytes);
  const unsigned char magic[8] = {0x93, 'N', 'U', 'M', 'P', 'Y', 1, 0};
  std::memcpy(out.data(), magic, 8);
  const auto len = static_cast<uint16_t>(dict.size());
  std::memcpy(out.data() + 8, &len, 2);
  std::memcpy(out.data() + 10, dict.data(), dict.size());
  if (count * elem_bytes > 0) std::memcpy(out.data() + 10 + dict.size(), data, count * elem_bytes);
  return out;
}

}  // namespace canopy::nn::tools
