// The CLI: bytes typed at the console (line editing, escape sequences, over-long lines), every
// line tokenised and run, `set` values parsed by the parameter store, `save` written to
// storage; then the saved image loads into a fresh store.
// Input: the first byte picks how the rest arrives: even = typed byte by byte (feed), odd =
// split at '\n' and each line run (execute).
#include <array>
#include <string_view>

#include "firmware/console/console.hpp"
#include "firmware/params/params.hpp"
#include "fuzz/fuzz.hpp"
#include "fuzz/storage.hpp"

namespace {

struct NullConsole final : canopy::hal::Console {
  std::size_t read(std::span<char>) override { return 0; }
  void write(std::span<const char>) override {}
};

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, std::size_t size) {
  using namespace canopy;
  fuzz::Bytes in(data, size);
  const bool typed = (in.u8() & 1u) == 0;
  NullConsole term;
  console::Cli cli(term, console::Cli::Config{"fuzz", "# ", true});
  params::ParamStore store;
  if (!store.add_group(fuzz::kFuzzParams)) __builtin_trap();
  fuzz::MemoryStorage storage(1024);
  cli.attach_params(&store, &storage);
  const std::string_view text = in.rest_as_text();
  if (typed) {
    for (char c : text) cli.feed(c);
    cli.feed('\n');
  } else {
    std::size_t b = 0;
    while (b <= text.size()) {
      std::size_t e = text.find('\n', b);
      if (e == std::string_view::npos) e = text.size();
      cli.execute(text.substr(b, e - b));
      b = e + 1;
    }
  }
  // Whatever the lines did, every value is within its range, and what `save` wrote loads back.
  for (std::size_t i = 0; i < store.size(); ++i) {
    const params::ParamDef& d = store.def(i);
    if (d.type == params::Type::kFloat) {
      const float v = *store.get_float(d.name);
      if (!(v >= d.min_f && v <= d.max_f)) __builtin_trap();
    }
  }
  cli.execute("save");
  params::ParamStore other;
  if (!other.add_group(fuzz::kFuzzParams)) __builtin_trap();
  const params::LoadReport r = other.load(storage);
  (void)r;
  for (std::size_t i = 0; i < store.size(); ++i) {
    std::array<char, params::kValueTextSize> a{}, b{};
    store.to_string(i, a);
    other.to_string(i, b);
    if (a != b) __builtin_trap();
  }
  return 0;
}
