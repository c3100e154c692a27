cmake_minimum_required(VERSION 3.18...3.31)
project(vtex LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(Python 3.11 COMPONENTS Interpreter Development.Module REQUIRED)
find_package(Threads REQUIRED)
execute_process(COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
                OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE nanobind_ROOT)
find_package(nanobind CONFIG REQUIRED)

# The core: plain C++17, no Python headers.
add_library(vtex_core STATIC cpp/deform.cpp cpp/bvh.cpp cpp/render.cpp cpp/boundary.cpp cpp/walk.cpp cpp/lighting.cpp cpp/shadowcache.cpp cpp/voxelize.cpp cpp/shading.cpp cpp/octree_build.cpp
  cpp/texel_check.cpp)
target_include_directories(vtex_core PUBLIC cpp)
set_target_properties(vtex_core PROPERTIES POSITION_INDEPENDENT_CODE ON)
target_link_libraries(vtex_core PUBLIC Threads::Threads)
# The octree build equals the numpy reference bit for bit: no fused multiply-adds there.
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  set_source_files_properties(cpp/octree_build.cpp cpp/texel_check.cpp PROPERTIES COMPILE_OPTIONS -ffp-contract=off)
endif()

nanobind_add_module(_core NB_STATIC bindings/module.cpp)
target_link_libraries(_core PRIVATE vtex_core)
install(TARGETS _core LIBRARY DESTINATION vtex)

# The gallery's scene files and the example meshes and volume travel in the wheel (vtex.examples), so that
# `vtex render fur_torus` and the docs' examples work from `pip install` alone.
install(DIRECTORY gallery/scenes/ DESTINATION vtex/scenes FILES_MATCHING PATTERN "*.toml")
install(DIRECTORY gallery/data/ DESTINATION vtex/data FILES_MATCHING PATTERN "*.ply" PATTERN "*.obj" PATTERN "*.vdb")
