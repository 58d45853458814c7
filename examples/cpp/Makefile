# Build the C++ frames implementation: `make` (or `make CXX=clang++`), `make clean`.
# Needs g++ (C++17) and nlohmann/json 3.x (Debian/Ubuntu: apt-get install g++ nlohmann-json3-dev).

CXX ?= g++
CXXFLAGS ?= -O2 -std=c++17 -Wall -Wextra -Werror

frames_impl: frames_impl.cpp
	$(CXX) $(CXXFLAGS) $< -o $@

.PHONY: clean
clean:
	rm -f frames_impl
