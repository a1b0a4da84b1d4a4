// The per-thread block cache behind PoolAllocator (sdcp/pool.hpp).
#include "sdcp/pool.hpp"

namespace sdcp::pool {
namespace {

constexpr unsigned kMinShift = 6, kMaxShift = 16;  // classes of 64 B .. 64 KiB
constexpr unsigned kClasses = kMaxShift - kMinShift + 1;

struct Block {
  Block* next;
};

// Trivially destructible, so it stays usable while the thread's other thread_local objects are
// destroyed (a model held by one of them may be freed after the flush below).
struct Cache {
  Block* head[kClasses];
  std::size_t bytes;
  bool armed, closed;
};
thread_local Cache cache{};

// Hands the thread's blocks back to the heap at its end; later frees go to the heap directly.
struct Flush {
  ~Flush() {
    for (unsigned c = 0; c < kClasses; ++c) {
      while (Block* b = cache.head[c]) {
        cache.head[c] = b->next;
        ::operator delete(b);
      }
    }
    cache.bytes = 0;
    cache.closed = true;
  }
};

// The class of a request: ceil(log2(bytes)) - kMinShift, or kClasses when it is too big to cache.
unsigned class_of(std::size_t bytes) {
  if (bytes <= (std::size_t{1} << kMinShift)) return 0;
  if (bytes > (std::size_t{1} << kMaxShift)) return kClasses;
  return static_cast<unsigned>(64 - __builtin_clzll(static_cast<unsigned long long>(bytes - 1))) - kMinShift;
}

}  // namespace

void* take(std::size_t bytes) {
  const unsigned c = class_of(bytes);
  if (c == kClasses) return ::operator new(bytes);
  // Always the whole class (even once this thread's cache is closed): the block may be freed on
  // another thread and cached there for any request of its class.
  const std::size_t size = std::size_t{1} << (c + kMinShift);
  if (Block* b = cache.closed ? nullptr : cache.head[c]) {
    cache.head[c] = b->next;
    cache.bytes -= size;
    return b;
  }
  return ::operator new(size);
}

void give(void* p, std::size_t bytes) noexcept {
  if (p == nullptr) return;
  const unsigned c = class_of(bytes);
  if (c == kClasses) return ::operator delete(p);
  const std::size_t size = std::size_t{1} << (c + kMinShift);
  if (cache.closed || cache.bytes + size > kCacheBytes) return ::operator delete(p);
  if (!cache.armed) {  // registers the flush at this thread's end (once)
    cache.armed = true;
    static thread_local Flush flush;
    (void)flush;
  }
  Block* b = static_cast<Block*>(p);
  b->next = cache.head[c];
  cache.head[c] = b;
  cache.bytes += size;
}

std::size_t cached_blocks() {
  std::size_t n = 0;
  for (unsigned c = 0; c < kClasses; ++c)
    for (const Block* b = cache.head[c]; b; b = b->next) ++n;
  return n;
}
std::size_t cached_bytes() { return cache.bytes; }

}  // namespace sdcp::pool
