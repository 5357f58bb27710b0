/* simstruc.h - a stand-in for Simulink's, enough to compile and step avis_sfun.c in the tests.
 * It keeps what the S-function declares (port widths, sample time, the DWork vector) in a plain
 * struct, so that the test can check them, and hands it the inputs, outputs and time it sets. */
#ifndef AVIS_MOCK_SIMSTRUC_H
#define AVIS_MOCK_SIMSTRUC_H
typedef double real_T;
typedef int int_T;
#define SS_DOUBLE 0
#define SS_OPTION_EXCEPTION_FREE_CODE 1
typedef struct SimStruct {
    int n_params, n_in, n_out, n_st, n_dwork, dwork_width, dwork_type, options;
    int in_width[3], out_width[3], feedthrough[3];
    double sample_time, offset_time, t;
    double *in[3], *out[3];
    void *dwork;
} SimStruct;
#define ssSetNumSFcnParams(S, n) ((S)->n_params = (n))
#define ssGetNumSFcnParams(S) ((S)->n_params)
#define ssGetSFcnParamsCount(S) 0
#define ssSetNumContStates(S, n) ((void)(n))
#define ssSetNumDiscStates(S, n) ((void)(n))
#define ssSetNumInputPorts(S, n) ((S)->n_in = (n), 1)
#define ssSetInputPortWidth(S, i, w) ((S)->in_width[i] = (w))
#define ssSetInputPortDirectFeedThrough(S, i, f) ((S)->feedthrough[i] = (f))
#define ssSetInputPortRequiredContiguous(S, i, f) ((void)(f))
#define ssSetNumOutputPorts(S, n) ((S)->n_out = (n), 1)
#define ssSetOutputPortWidth(S, i, w) ((S)->out_width[i] = (w))
#define ssSetNumSampleTimes(S, n) ((S)->n_st = (n))
#define ssSetNumDWork(S, n) ((S)->n_dwork = (n))
#define ssSetDWorkWidth(S, i, w) ((S)->dwork_width = (w))
#define ssSetDWorkDataType(S, i, t) ((S)->dwork_type = (t))
#define ssSetOptions(S, o) ((S)->options = (o))
#define ssSetSampleTime(S, i, t) ((S)->sample_time = (t))
#define ssSetOffsetTime(S, i, t) ((S)->offset_time = (t))
#define ssGetDWork(S, i) ((S)->dwork)
#define ssGetInputPortRealSignal(S, i) ((const real_T *)(S)->in[i])
#define ssGetOutputPortRealSignal(S, i) ((S)->out[i])
#define ssGetT(S) ((S)->t)
#endif
