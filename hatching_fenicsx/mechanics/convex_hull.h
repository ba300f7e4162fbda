/* Declarations of convex_hull.c (cffi's cdef reads them too: plain C, no preprocessor lines). */

/* Andrew's monotone chain over n distinct points xy (n, 2) sorted by x, then y: writes the indices of the
   convex hull's vertices, counter-clockwise from the first point, into hull (n entries; work: scratch of n
   entries) and returns their number.  A vertex without a counter-clockwise turn (collinear)
   is left out. */
int64_t monotone_chain(int64_t n, const double *xy, int64_t *hull, int64_t *work);
