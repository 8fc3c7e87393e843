// canopy-fw's log folder for MAVLink log download. See log_dir.hpp.
#include "boards/sitl/log_dir.hpp"

#include <dirent.h>
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <climits>
#include <cstdlib>
#include <cstring>

namespace canopy::boards::sitl {
namespace {

constexpr const char* kLogSuffix = ".ulg";

std::string real_path(const std::string& p) {
  char buf[PATH_MAX];
  return ::realpath(p.c_str(), buf) != nullptr ? std::string(buf) : std::string();
}

bool ends_with(const std::string& s, const char* suffix) {
  const std::size_t n = std::strlen(suffix);
  return s.size() > n && s.compare(s.size() - n, n, suffix) == 0;
}

}  // namespace

bool LogDirectory::open(const std::string& dir, const std::string& writing, std::string& error) {
  struct stat st{};
  if (::stat(dir.c_str(), &st) != 0) {
    error = "--log-dir " + dir + ": " + std::strerror(errno);
    return false;
  }
  if (!S_ISDIR(st.st_mode)) {
    error = "--log-dir " + dir + ": not a folder";
    return false;
  }
  DIR* d = ::opendir(dir.c_str());
  if (d == nullptr) {
    error = "--log-dir " + dir + ": " + std::strerror(errno);
    return false;
  }
  ::closedir(d);
  dir_ = dir;
  // The file may not exist yet (the flight log opens it later): resolve its folder instead.
  if (!writing.empty()) {
    const std::size_t slash = writing.rfind('/');
    const std::string folder = slash == std::string::npos ? "." : (slash == 0 ? "/" : writing.substr(0, slash));
    const std::string name = slash == std::string::npos ? writing : writing.substr(slash + 1);
    writing_ = real_path(folder) + "/" + name;
  }
  return true;
}

uint16_t LogDirectory::refresh() {
  close_file();
  logs_.clear();
  DIR* d = ::opendir(dir_.c_str());
  if (d == nullptr) return 0;
  const std::string folder = real_path(dir_);
  std::vector<std::string> names;
  for (struct dirent* e = ::readdir(d); e != nullptr; e = ::readdir(d)) {
    const std::string name = e->d_name;
    if (!ends_with(name, kLogSuffix)) continue;
    if (!writing_.empty() && folder + "/" + name == writing_) continue;   // still being written
    names.push_back(name);
  }
  ::closedir(d);
  std::sort(names.begin(), names.end());
  if (names.size() > kMaxLogs) names.erase(names.begin(), names.end() - kMaxLogs);
  for (const std::string& name : names) {
    const std::string path = dir_ + "/" + name;
    struct stat st{};
    if (::stat(path.c_str(), &st) != 0 || !S_ISREG(st.st_mode) || st.st_size > INT32_MAX) continue;
    Log log{path, {}};
    log.entry.size = static_cast<uint32_t>(st.st_size);
    log.entry.time_utc = st.st_mtime > 0 && st.st_mtime <= UINT32_MAX ? static_cast<uint32_t>(st.st_mtime) : 0;
    logs_.push_back(std::move(log));
  }
  return count();
}

bool LogDirectory::entry(uint16_t id, Entry& out) const {
  if (id >= logs_.size()) return false;
  out = logs_[id].entry;
  return true;
}

int32_t LogDirectory::read(uint16_t id, uint32_t ofs, std::span<uint8_t> out) {
  if (id >= logs_.size()) return -1;
  if (ofs >= logs_[id].entry.size) return 0;   // the size listed, even if the file grew since
  if (fd_ < 0 || fd_id_ != id) {
    close_file();
    fd_ = ::open(logs_[id].path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd_ < 0) return -1;
    fd_id_ = id;
  }
  const std::size_t want = std::min<std::size_t>(out.size(), logs_[id].entry.size - ofs);
  ssize_t n = -1;
  do {
    n = ::pread(fd_, out.data(), want, static_cast<off_t>(ofs));
  } while (n < 0 && errno == EINTR);
  return n < 0 ? -1 : static_cast<int32_t>(n);
}

const char* LogDirectory::erase_all() {
  close_file();
  erase_error_.clear();
  for (const Log& log : logs_) {
    if (::unlink(log.path.c_str()) != 0 && errno != ENOENT && erase_error_.empty()) {
      erase_error_ = log.path.substr(log.path.rfind('/') + 1) + ": " + std::strerror(errno);
    }
  }
  refresh();
  return erase_error_.empty() ? nullptr : erase_error_.c_str();
}

void LogDirectory::close_file() {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
}

}  // namespace canopy::boards::sitl
