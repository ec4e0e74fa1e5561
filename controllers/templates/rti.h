/* The real-time iteration of corridor-nmpc, split into preparation and feedback
   (controllers/rti.py). Generated from controllers/templates/rti.h for one NLP.

   Re-entrant: every solver state is the caller's (corridor_rti_new), so threads may each use
   their own; one state is used by one thread at a time. */
#ifndef CORRIDOR_RTI_H
#define CORRIDOR_RTI_H

#ifdef __cplusplus
extern "C" {
#endif

#define CORRIDOR_RTI_N_W @{n_w}      /* decision variables w */
#define CORRIDOR_RTI_N_G @{n_g}      /* constraint rows g */
#define CORRIDOR_RTI_N_P @{n_pf}     /* parameters p = [P; theta] */
/* out = [w (N_W), lam_w (N_W), lam_g (N_G), max|e_lat|, |grad L|, |grad J|, violation,
   sum |lam|] */
#define CORRIDOR_RTI_N_OUT (2 * CORRIDOR_RTI_N_W + CORRIDOR_RTI_N_G + 5)

typedef struct corridor_rti corridor_rti;

/* A new solver state (NULL when out of memory); corridor_rti_free releases it. */
corridor_rti *corridor_rti_new(void);
void corridor_rti_free(corridor_rti *s);

/* Preparation, before the measurement: linearise the NLP at the guess (w, lam_w, lam_g) with
   the predicted parameters p (the convexified Hessian, the gradient, the constraint rows and
   their sensitivities to p), factorise the QP's Hessian and the constraints in its basis, and
   factorise the working set of the guess's active bounds and rows. 0 on success. */
int corridor_rti_prepare(corridor_rti *s, const double *w, const double *p, const double *lam_w,
                         const double *lam_g);

/* Feedback, once the parameters p are known: the prepared QP's vectors corrected to first order
   in p - p_prepared, the active-set solve from the prepared working set, the full step, and the
   KKT check of the new iterate at p. Writes CORRIDOR_RTI_N_OUT values into out. 0: the QP was
   solved; 1: not solved (out holds the guess); 2: not prepared. The verdict on the iterate is
   the caller's, from the check's residuals. */
int corridor_rti_feedback(corridor_rti *s, const double *p, double *out);

/* Iterations of the last feedback's QP solve (DAQP). */
int corridor_rti_qp_iterations(const corridor_rti *s);

#ifdef __cplusplus
}
#endif
#endif
