# Loaded by .ci/bootstrap into every ament_cmake package it builds from the ROS wheels
# (colcon --cmake-args -DCMAKE_PROJECT_INCLUDE=<this file>); a ROS install never loads it.
#
# The wheels' exported <pkg>::<pkg>__rosidl_generator_py targets name the Python and NumPy
# include directories of the machine that built the wheels (/opt/python/cp311-cp311/...), which
# exist nowhere else, so CMake refuses to generate any interface package that depends on them.
# At the end of the package's CMakeLists.txt (after its find_package calls), each such target
# gets this machine's directories: what rosidl_generator_py exports when it builds here.

function(_stable_vf_fix_wheel_python_includes)
  get_directory_property(_targets IMPORTED_TARGETS)
  set(_fixed "")
  foreach(_target IN LISTS _targets)
    if(NOT _target MATCHES "__rosidl_generator_py$")
      continue()
    endif()
    get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
    set(_missing FALSE)
    foreach(_dir IN LISTS _dirs)
      if(NOT _dir MATCHES "^\\$<" AND NOT IS_DIRECTORY "${_dir}")
        set(_missing TRUE)
      endif()
    endforeach()
    if(_missing)
      if(NOT Python3_INCLUDE_DIRS OR NOT Python3_NumPy_INCLUDE_DIRS)
        find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module NumPy)
      endif()
      set_target_properties(${_target} PROPERTIES
        INTERFACE_INCLUDE_DIRECTORIES "${Python3_INCLUDE_DIRS};${Python3_NumPy_INCLUDE_DIRS}")
      list(APPEND _fixed ${_target})
    endif()
  endforeach()
  if(_fixed)
    message(STATUS "wheel workaround: Python include directories of this machine for ${_fixed}")
  endif()
endfunction()

cmake_language(DEFER DIRECTORY "${CMAKE_SOURCE_DIR}" CALL _stable_vf_fix_wheel_python_includes)
