/* Steps avis_sfun.c through the mock simstruc.h: reads samples of [t, floor_acc 6, base_acc 6, x] (14
 * doubles) from argv[1], writes [base_voltage 6, stage_current, good] (8 doubles) per sample to argv[2],
 * and prints what the S-function declared. */
#include <stdio.h>
#include <stdlib.h>
#include "avis_sfun.c"

int main(int argc, char **argv)
{
    SimStruct S = {0};
    double in[14], u[3][6], y[3][6];
    FILE *fi, *fo;
    int i;
    if (argc != 3 || !(fi = fopen(argv[1], "rb")) || !(fo = fopen(argv[2], "wb")))
        return 2;
    mdlInitializeSizes(&S);
    mdlInitializeSampleTimes(&S);
    S.dwork = malloc((size_t)S.dwork_width * (S.dwork_type == SS_DOUBLE ? sizeof(double) : 1));
    for (i = 0; i < 3; i++) {
        S.in[i] = u[i];
        S.out[i] = y[i];
    }
    mdlStart(&S);
    while (fread(in, sizeof(double), 14, fi) == 14) {
        S.t = in[0];
        for (i = 0; i < 6; i++) {
            u[0][i] = in[1 + i];
            u[1][i] = in[7 + i];
        }
        u[2][0] = in[13];
        mdlOutputs(&S, 0);
        fwrite(y[0], sizeof(double), 6, fo);
        fwrite(y[1], sizeof(double), 1, fo);
        fwrite(y[2], sizeof(double), 1, fo);
    }
    mdlTerminate(&S);
    printf("{\"inputs\": [%d, %d, %d], \"outputs\": [%d, %d, %d], \"feedthrough\": [%d, %d, %d], "
           "\"sample_time\": %.17g, \"dwork_width\": %d, \"dwork_double\": %d, \"state_size\": %lu}\n",
           S.in_width[0], S.in_width[1], S.in_width[2], S.out_width[0], S.out_width[1], S.out_width[2],
           S.feedthrough[0], S.feedthrough[1], S.feedthrough[2], S.sample_time, S.dwork_width, S.dwork_type == SS_DOUBLE,
           avis_state_size());
    fclose(fi);
    fclose(fo);
    free(S.dwork);
    return 0;
}
