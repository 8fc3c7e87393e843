// Binary and model lookup shared by canopy and canopy-evaluate (see launcher.hpp).
#include <limits.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cstdlib>

#include "sitl/launcher/launcher.hpp"

namespace canopy::sitl::launcher {
namespace {
constexpr int kTreeSearchLevels = 5;   // bin/ -> build/<preset>/ -> build/ -> repo
}  // namespace

bool is_file(const std::string& path) {
  struct stat st{};
  return ::stat(path.c_str(), &st) == 0 && S_ISREG(st.st_mode);
}

bool is_executable(const std::string& path) { return is_file(path) && ::access(path.c_str(), X_OK) == 0; }

std::string self_dir() {
  char buf[PATH_MAX];
  const ssize_t n = ::readlink("/proc/self/exe", buf, sizeof buf - 1);
  if (n <= 0) return ".";
  buf[n] = '\0';
  const std::string s(buf);
  const auto slash = s.rfind('/');
  return slash == std::string::npos ? "." : s.substr(0, slash);
}

std::vector<std::string> tree_dirs(const std::string& rel) {
  std::vector<std::string> dirs{self_dir() + "/../share/canopy/" + rel};   // installed: <prefix>/bin
  std::string up = self_dir();
  for (int i = 0; i < kTreeSearchLevels; ++i) {
    dirs.push_back(up + "/" + rel);
    up += "/..";
  }
#ifdef CANOPY_SOURCE_DIR
  dirs.push_back(std::string(CANOPY_SOURCE_DIR) + "/" + rel);
#endif
  return dirs;
}

std::vector<std::string> model_dirs() {
  std::vector<std::string> dirs;
  if (const char* e = std::getenv("CANOPY_MODEL_DIR"); e && *e) dirs.emplace_back(e);
  for (std::string& d : tree_dirs("nn/models")) dirs.push_back(std::move(d));
  return dirs;
}

std::string find_model(const std::string& file) {
  for (const std::string& d : model_dirs()) {
    const std::string p = d + "/" + file;
    if (is_file(p)) return p;
  }
  return {};
}

std::string binary_env_var(const std::string& name) {
  std::string env = "CANOPY_" + (name.rfind("canopy-", 0) == 0 ? name.substr(7) : name);
  std::transform(env.begin(), env.end(), env.begin(),
                 [](char c) { return c == '-' ? '_' : static_cast<char>(std::toupper(static_cast<unsigned char>(c))); });
  return env;
}

BinaryLookup lookup_binary(const std::string& name, const std::vector<std::string>& build_dirs) {
  BinaryLookup r;
  r.env = binary_env_var(name);
  if (const char* e = std::getenv(r.env.c_str()); e && *e) {
    if (is_executable(e)) {
      r.path = e;
    } else {
      r.error = "$" + r.env + "=" + e + " is not an executable";
    }
    return r;
  }
  const std::string dir = self_dir();
  std::vector<std::string> candidates{dir + "/" + name};
  for (const std::string& sub : build_dirs) candidates.push_back(dir + "/../" + sub + "/" + name);
  candidates.push_back(dir + "/../bin/" + name);
  for (const std::string& c : candidates) {
    if (is_executable(c)) {
      r.path = c;
      return r;
    }
  }
  return r;
}

}  // namespace canopy::sitl::launcher
