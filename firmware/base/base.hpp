// base: the few vocabulary types every module shares: Expected<T, E> for runtime faults,
// saturating fault counters, the programmer-error assert, and FieldDesc (how a plain struct
// such as a topic describes its fields to a logger or a link without hand-written strings).
// Never allocates, never throws; safe from interrupts.
#pragma once

#include <cstddef>
#include <cstdint>
#include <type_traits>
#include <utility>

namespace canopy {

// Programmer errors (broken preconditions). On host builds this aborts with the location;
// board builds route it to the board's fault handler via canopy_assert_failed().
[[noreturn]] void assert_failed(const char* file, int line, const char* expr);
#define CANOPY_ASSERT(expr) \
  ((expr) ? static_cast<void>(0) : ::canopy::assert_failed(__FILE__, __LINE__, #expr))

// Returned instead of a T when an operation fails: names the fault, never silent.
template <typename E>
struct Unexpected {
  E error;
};
template <typename E>
constexpr Unexpected<E> unexpected(E e) { return Unexpected<E>{e}; }

// A minimal std::expected (C++23) for C++20 without exceptions. T and E must be trivially
// destructible-friendly value types (enums, structs of numbers).
template <typename T, typename E>
class Expected {
 public:
  constexpr Expected(T value) : ok_(true), value_(value) {}  // NOLINT(implicit)
  constexpr Expected(Unexpected<E> u) : ok_(false), error_(u.error) {}  // NOLINT(implicit)
  constexpr bool has_value() const { return ok_; }
  constexpr explicit operator bool() const { return ok_; }
  constexpr const T& value() const { CANOPY_ASSERT(ok_); return value_; }
  constexpr T& value() { CANOPY_ASSERT(ok_); return value_; }
  constexpr const T& operator*() const { return value(); }
  constexpr const T* operator->() const { return &value(); }
  constexpr E error() const { CANOPY_ASSERT(!ok_); return error_; }

 private:
  bool ok_;
  T value_{};
  E error_{};
};

// Expected<void, E>.
template <typename E>
class Status {
 public:
  constexpr Status() : ok_(true) {}
  constexpr Status(Unexpected<E> u) : ok_(false), error_(u.error) {}  // NOLINT(implicit)
  constexpr bool has_value() const { return ok_; }
  constexpr explicit operator bool() const { return ok_; }
  constexpr E error() const { CANOPY_ASSERT(!ok_); return error_; }

 private:
  bool ok_;
  E error_{};
};

// A counter that sticks at its maximum instead of wrapping (fault counters shown by the CLI).
struct SaturatingCounter {
  uint32_t value = 0;
  constexpr void bump() { if (value != UINT32_MAX) ++value; }
};

// One field of a plain struct, described for self-describing formats (ULog FORMAT messages,
// CSV headers): the struct's own tables list them in declaration order, offsets from offsetof.
enum class FieldType : std::uint8_t {
  kUint8, kInt8, kUint16, kInt16, kUint32, kInt32, kUint64, kInt64, kFloat, kDouble, kBool, kChar
};
struct FieldDesc {
  const char* name;          // e.g. "q" (ULog names: [a-z0-9_], no spaces)
  FieldType type;
  std::uint16_t array_len;   // 1 for a scalar
  std::uint16_t offset;      // offsetof(Struct, field)
};
// A whole struct: its name (ULog message name, PX4's uORB name where one fits), its size and
// its fields. Every such struct begins with `uint64_t timestamp` (board microseconds).
struct StructDesc {
  const char* name;
  const FieldDesc* fields;
  std::uint16_t field_count;
  std::uint16_t size;        // sizeof(Struct)
};

}  // namespace canopy
