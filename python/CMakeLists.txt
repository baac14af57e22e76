# The perigrain Python package (pure Python: numpy, pandas, h5py; matplotlib for
# perigrain.figures), copied to <build>/share/perigrain/python/perigrain/ and installed
# to <prefix>/share/perigrain/python/perigrain/, where the figure scripts find it
# (and users, with PYTHONPATH=<prefix>/share/perigrain/python).
set(PERIGRAIN_PYTHON_FILES __init__.py fields.py run.py study.py figures.py)
foreach(f ${PERIGRAIN_PYTHON_FILES})
  configure_file(perigrain/${f} ${PROJECT_BINARY_DIR}/share/perigrain/python/perigrain/${f} COPYONLY)
  install(FILES perigrain/${f} DESTINATION share/perigrain/python/perigrain)
endforeach()
