/* The critics' output layer, q[j][i] = b[j] + sum_k h[j][i][k] w[j][k] (one unit per head, eq. 38), summed
 * in the order of k from the bias with every product rounded on its own (no FMA: the package's C flags
 * have -ffp-contract=off). That is how MKL's batched gemm forms torch.baddbmm on these shapes, 3-7x slower
 * than the arithmetic needs; rlfd/networks/output_layer.py uses this kernel only where it has checked
 * that it gives baddbmm's bits on the machine (docs/benchmarks.md). Eight rows advance together so
 * that their sums run side by side; each row's own order is unchanged. */

#define ROWS 8

void output_layer(int heads, int rows, int width, const float *h, const float *w, const float *b, float *q) {
    for (int j = 0; j < heads; j++) {
        const float *hj = h + (long)j * rows * width, *wj = w + (long)j * width;
        const float bias = b[j];
        float *qj = q + (long)j * rows;
        int i = 0;
        for (; i + ROWS <= rows; i += ROWS) {
            float acc[ROWS];
            for (int r = 0; r < ROWS; r++) acc[r] = bias;
            for (int k = 0; k < width; k++) {
                const float wk = wj[k];
                for (int r = 0; r < ROWS; r++) acc[r] = acc[r] + hj[(long)(i + r) * width + k] * wk;
            }
            for (int r = 0; r < ROWS; r++) qj[i + r] = acc[r];
        }
        for (; i < rows; i++) {
            float acc = bias;
            for (int k = 0; k < width; k++) acc = acc + hj[(long)i * width + k] * wj[k];
            qj[i] = acc;
        }
    }
}
