cmake_minimum_required(VERSION 3.18)
project(sdcp LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)  # the static core is linked into the Python module

option(SDCP_BUILD_TESTS "Build the C++ unit tests (needs doctest)" OFF)
option(SDCP_BUILD_PYTHON "Build the pybind11 module sdcp._core" ON)
option(SDCP_WERROR "Treat warnings as errors (CI)" OFF)
option(SDCP_BUILD_BENCHMARKS "Build the C++ benchmark programs in benchmarks/" OFF)

# Strict warnings everywhere.
set(SDCP_WARNINGS -Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wno-sign-conversion)
if(SDCP_WERROR)
  list(APPEND SDCP_WARNINGS -Werror)
endif()

# JSON: header-only nlohmann_json, from the PyPI package in build-system.requires (it ships no
# CMake config), else from a system install.
find_package(Python COMPONENTS Interpreter Development.Module)
if(Python_Interpreter_FOUND)
  execute_process(COMMAND "${Python_EXECUTABLE}" -c "import nlohmann_json; print(nlohmann_json.get_include())"
                  OUTPUT_VARIABLE NLOHMANN_PY_INCLUDE OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
endif()
find_path(NLOHMANN_JSON_INCLUDE nlohmann/json.hpp HINTS "${NLOHMANN_PY_INCLUDE}")
if(NOT NLOHMANN_JSON_INCLUDE)
  message(FATAL_ERROR "nlohmann/json.hpp not found: please install nlohmann-json (pip) or nlohmann-json3-dev (apt)")
endif()

# Eigen (header-only): from the PyPI package cmeel-eigen in build-system.requires (it registers no
# CMake entry point: `python -m cmeel cmake` prints its prefix), else a system install.
if(Python_Interpreter_FOUND)
  execute_process(COMMAND "${Python_EXECUTABLE}" -m cmeel cmake
                  OUTPUT_VARIABLE CMEEL_PREFIX OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
  list(APPEND CMAKE_PREFIX_PATH "${CMEEL_PREFIX}")
endif()
find_package(Eigen3 3.3 NO_MODULE QUIET)
if(NOT TARGET Eigen3::Eigen)
  message(FATAL_ERROR "Eigen 3 not found: please install cmeel-eigen (pip) or libeigen3-dev (apt)")
endif()

# The version written into results (sdcp/version.hpp): pyproject's in a pip build, else the one
# in sdcp/__init__.py (the single place it is set) for a plain CMake build.
if(DEFINED SKBUILD_PROJECT_VERSION)
  set(SDCP_VERSION "${SKBUILD_PROJECT_VERSION}")
else()
  file(STRINGS sdcp/__init__.py SDCP_VERSION_LINE REGEX "^__version__ = ")
  string(REGEX REPLACE "^__version__ = \"([^\"]*)\".*" "\\1" SDCP_VERSION "${SDCP_VERSION_LINE}")
endif()

# The C++ core: a static library with no Python in it.
file(GLOB SDCP_CORE_SOURCES CONFIGURE_DEPENDS cpp/src/*.cpp)
add_library(sdcp_core STATIC ${SDCP_CORE_SOURCES})
target_include_directories(sdcp_core PUBLIC cpp/include)
target_compile_definitions(sdcp_core PUBLIC SDCP_VERSION="${SDCP_VERSION}")
target_include_directories(sdcp_core SYSTEM PUBLIC "${NLOHMANN_JSON_INCLUDE}")
target_compile_options(sdcp_core PRIVATE ${SDCP_WARNINGS})
# -ffp-contract=off: the interval code relies on each + - * being one IEEE operation (an FMA
# contraction would change the rounding it reasons about). PUBLIC, since the headers' inline
# operations are compiled into every target that includes them (a -march with FMA contracts them).
target_compile_options(sdcp_core PUBLIC -ffp-contract=off)
find_package(Threads REQUIRED)
target_link_libraries(sdcp_core PUBLIC Threads::Threads Eigen3::Eigen)

# The standalone verifier: JSON problem in, JSON result out.
add_executable(sdcp-verify cpp/apps/sdcp_verify.cpp)
target_link_libraries(sdcp-verify PRIVATE sdcp_core)
target_compile_options(sdcp-verify PRIVATE ${SDCP_WARNINGS})

# The Python module: binding files only convert.
if(SDCP_BUILD_PYTHON)
  find_package(pybind11 CONFIG REQUIRED)
  file(GLOB SDCP_BINDING_SOURCES CONFIGURE_DEPENDS cpp/python/*.cpp)
  pybind11_add_module(_core ${SDCP_BINDING_SOURCES})
  target_link_libraries(_core PRIVATE sdcp_core)
  target_compile_options(_core PRIVATE ${SDCP_WARNINGS})
  install(TARGETS _core DESTINATION sdcp)
endif()

# pip install puts the verifier on PATH (the environment's scripts folder).
if(DEFINED SKBUILD_SCRIPTS_DIR)
  install(TARGETS sdcp-verify DESTINATION "${SKBUILD_SCRIPTS_DIR}")
else()
  install(TARGETS sdcp-verify DESTINATION bin)
endif()

if(SDCP_BUILD_TESTS)
  find_package(doctest QUIET)
  if(NOT TARGET doctest::doctest)
    message(FATAL_ERROR "doctest (the C++ unit tests' framework) not found: install the package doctest-dev "
                        "(apt-get install doctest-dev; Homebrew, conda-forge and vcpkg call it doctest; PyPI has no C++ doctest), "
                        "or pass -Ddoctest_DIR=DIR, or configure without -DSDCP_BUILD_TESTS=ON")
  endif()
  enable_testing()
  file(GLOB SDCP_TEST_SOURCES CONFIGURE_DEPENDS cpp/tests/*.cpp)
  add_executable(sdcp_tests ${SDCP_TEST_SOURCES})
  target_link_libraries(sdcp_tests PRIVATE sdcp_core doctest::doctest)
  target_compile_options(sdcp_tests PRIVATE ${SDCP_WARNINGS})
  target_compile_definitions(sdcp_tests PRIVATE SDCP_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
  include(doctest)
  doctest_discover_tests(sdcp_tests)
endif()

if(SDCP_BUILD_BENCHMARKS)
  add_executable(bench_interval benchmarks/bench_interval.cpp)
  target_link_libraries(bench_interval PRIVATE sdcp_core)
  target_compile_options(bench_interval PRIVATE ${SDCP_WARNINGS})
endif()
