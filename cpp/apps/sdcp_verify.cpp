#include <cstdio>
int main() { std::puts("sdcp-verify"); return 0; }
