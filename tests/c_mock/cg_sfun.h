/* cg_sfun.h - empty stand-in of Simulink Coder's (the tests compile avis_sfun.c without MATLAB_MEX_FILE). */
