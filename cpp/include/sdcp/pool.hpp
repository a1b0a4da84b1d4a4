// Storage of Taylor models from a per-thread cache of freed blocks.
//
// A step of the engine makes and drops a few dozen models whose linear parts have the same few
// lengths (the branch's symbols); with std::allocator each is a malloc and a free (~140
// instructions a pair, 5 % of the tight model). Here a freed block goes on its thread's list for
// its size class (a power of two, 64 B to 64 KiB) and the next request of that class takes it
// back: no heap call once a thread is warm. Any block may be freed on any thread (blocks are plain
// ::operator new blocks; the lists only keep them), each thread keeps at most kCacheBytes, and a
// thread's lists are handed back to the heap when it ends.
#pragma once

#include <cstddef>
#include <new>
#include <type_traits>

namespace sdcp {
namespace pool {

constexpr std::size_t kCacheBytes = std::size_t{1} << 20;  // per thread
void* take(std::size_t bytes);                             // at least `bytes`, aligned as ::operator new
void give(void* p, std::size_t bytes) noexcept;            // `bytes`: as given to take
// Blocks cached on this thread and their total bytes (for tests).
std::size_t cached_blocks();
std::size_t cached_bytes();

}  // namespace pool

template <class T>
struct PoolAllocator {
  using value_type = T;
  using is_always_equal = std::true_type;  // any instance frees what any other allocated
  PoolAllocator() = default;
  template <class U>
  PoolAllocator(const PoolAllocator<U>&) noexcept {}
  T* allocate(std::size_t n) {
    static_assert(alignof(T) <= __STDCPP_DEFAULT_NEW_ALIGNMENT__, "over-aligned types need aligned new");
    if (n > static_cast<std::size_t>(-1) / sizeof(T)) throw std::bad_array_new_length();
    return static_cast<T*>(pool::take(n * sizeof(T)));
  }
  void deallocate(T* p, std::size_t n) noexcept { pool::give(p, n * sizeof(T)); }
  template <class U>
  bool operator==(const PoolAllocator<U>&) const noexcept { return true; }
  template <class U>
  bool operator!=(const PoolAllocator<U>&) const noexcept { return false; }
};

}  // namespace sdcp
