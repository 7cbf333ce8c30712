# moldcell_modules_built(OUT module...): OUT is TRUE when every named module library is part of
# this build (MOLDCELL_MODULES may leave some out), FALSE otherwise.
function(moldcell_modules_built out)
  foreach(module ${ARGN})
    if(NOT TARGET moldcell_${module})
      set(${out} FALSE PARENT_SCOPE)
      return()
    endif()
  endforeach()
  set(${out} TRUE PARENT_SCOPE)
endfunction()
