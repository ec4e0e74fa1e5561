/* The real-time iteration of corridor-nmpc, split into preparation and feedback
   (controllers/rti.py; the declarations in rti.h). Generated from controllers/templates/rti.c
   for one NLP, compiled with the CasADi-generated functions it calls (rti_functions.c:
   @{lin}, @{bounds}, @{check}) and DAQP 0.5.1.

   The QP of one SQP iteration at the guess w (full step, as sqpmethod's with max_iter 1):
     min_d  1/2 d'H d + f'd   s.t.  lbw - w <= d <= ubw - w,  lbg - c <= A d <= ubg - c,
   H the convexified Hessian of the Lagrangian, f the cost gradient, c the rows, A their
   Jacobian, all at (w, p_prepared). The feedback corrects the vectors to first order in the
   parameters: f + Hwp (p - p_prepared), c + Ap (p - p_prepared), with Hwp the Lagrangian's
   cross derivative (the initial-value embedding: x0 and the reference as variables fixed by
   their values) and Ap the rows' Jacobian in p; with p = p_prepared it is that SQP iteration's
   QP exactly. */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <daqp/api.h>
#include <daqp/utils.h>
#include "rti.h"
#include "rti_functions.h"

#define NW CORRIDOR_RTI_N_W
#define NG CORRIDOR_RTI_N_G
#define NP CORRIDOR_RTI_N_P
#define NTHETA_OFFSET @{theta_offset}  /* index of theta in p */
#define NM (NW + NG)
#define NG1 (NG > 0 ? NG : 1)

struct corridor_rti {
  DAQPProblem qp;
  DAQPWorkspace work;
  DAQPSettings settings;
  DAQPResult res;
  int setup;  /* 1 while work holds a prepared QP */
  int iterations;
  double H[NW * NW], A[NG1 * NW], f[NW], blower[NM], bupper[NM], lam[NM], x[NW];
  int sense[NM];
  double w[NW], lam_w[NW], lam_g[NG1], p[NP];
  double f0[NW], c0[NG1], c[NG1], Hwp[NW * NP], Ap[NG1 * NP];
  double lbw[NW], ubw[NW], lbg[NG1], ubg[NG1];
  const casadi_real *arg[@{sz_arg}];
  casadi_real *res_[@{sz_res}];
  casadi_int iw[@{sz_iw}];
  casadi_real work_[@{sz_w}];
};

corridor_rti *corridor_rti_new(void) {
  corridor_rti *s = (corridor_rti *)calloc(1, sizeof(corridor_rti));
  if (!s) return 0;
  daqp_default_settings(&s->settings);
  return s;
}

static void release_qp(corridor_rti *s) {
  if (!s->setup) return;
  s->work.settings = 0; /* ours, not DAQP's to free */
  free_daqp_workspace(&s->work);
  free_daqp_ldp(&s->work);
  s->setup = 0;
}

void corridor_rti_free(corridor_rti *s) {
  if (!s) return;
  release_qp(s);
  free(s);
}

int corridor_rti_qp_iterations(const corridor_rti *s) { return s->iterations; }

/* DAQP's sense flags from a dual guess: lam < 0 the lower bound active (3), lam > 0 the upper
   one (1), an equality immutable (5); a bound beyond +-1e20 is never marked. */
static int hot_sense(double lam, double lb, double ub) {
  if (lb == ub) return 5;
  if (lam < 0 && lb > -1e20) return 3;
  if (lam > 0 && ub < 1e20) return 1;
  return 0;
}

static void set_sense(corridor_rti *s, int hot) {
  int i;
  for (i = 0; i < NW; ++i)
    s->sense[i] = hot ? hot_sense(s->lam_w[i], s->lbw[i], s->ubw[i]) : (s->lbw[i] == s->ubw[i] ? 5 : 0);
  for (i = 0; i < NG; ++i)
    s->sense[NW + i] = hot ? hot_sense(s->lam_g[i], s->lbg[i], s->ubg[i]) : (s->lbg[i] == s->ubg[i] ? 5 : 0);
}

static int any_hot(const corridor_rti *s) {
  int i;
  for (i = 0; i < NM; ++i) if (s->sense[i] == 1 || s->sense[i] == 3) return 1;
  return 0;
}

/* The QP's bounds on the step from the variable bounds at w and the rows' values c. */
static void set_bounds(corridor_rti *s, const double *c) {
  int i;
  for (i = 0; i < NW; ++i) {
    s->blower[i] = s->lbw[i] - s->w[i];
    s->bupper[i] = s->ubw[i] - s->w[i];
  }
  for (i = 0; i < NG; ++i) {
    s->blower[NW + i] = s->lbg[i] - c[i];
    s->bupper[NW + i] = s->ubg[i] - c[i];
  }
}

static int eval_bounds(corridor_rti *s, const double *p) {
  s->arg[0] = p + NTHETA_OFFSET;
  s->res_[0] = s->lbw; s->res_[1] = s->ubw; s->res_[2] = s->lbg; s->res_[3] = s->ubg;
  return @{bounds}(s->arg, s->res_, s->iw, s->work_, 0);
}

/* Set up DAQP on the current H, f, A and bounds from the working set of s->sense; a dependent
   hot working set starts cold. */
static int setup_qp(corridor_rti *s) {
  int flag, hot = any_hot(s);
  s->qp.n = NW;
  s->qp.m = NM;
  s->qp.ms = NW;
  s->qp.H = s->H;
  s->qp.f = s->f;
  s->qp.A = s->A;
  s->qp.bupper = s->bupper;
  s->qp.blower = s->blower;
  s->qp.sense = s->sense;
  s->res.x = s->x;
  s->res.lam = s->lam;
  s->work.settings = &s->settings;
  flag = setup_daqp(&s->qp, &s->work, 0);
  if (hot && flag == EXIT_OVERDETERMINED_INITIAL) {
    free_daqp_ldp(&s->work);
    set_sense(s, 0);
    s->work.settings = &s->settings;
    flag = setup_daqp(&s->qp, &s->work, 0);
  }
  if (flag < 0) { /* setup_daqp frees its workspace on failure, not the LDP */
    s->work.settings = 0;
    free_daqp_ldp(&s->work);
    return 1;
  }
  s->setup = 1;
  return 0;
}

int corridor_rti_prepare(corridor_rti *s, const double *w, const double *p, const double *lam_w,
                         const double *lam_g) {
  release_qp(s);
  memcpy(s->w, w, sizeof(s->w));
  memcpy(s->p, p, sizeof(s->p));
  memcpy(s->lam_w, lam_w, sizeof(s->lam_w));
  if (NG > 0) memcpy(s->lam_g, lam_g, NG * sizeof(double));
  s->arg[0] = s->w; s->arg[1] = s->p; s->arg[2] = s->lam_w; s->arg[3] = s->lam_g;
  s->res_[0] = s->H; s->res_[1] = s->f0; s->res_[2] = s->A; s->res_[3] = s->c0;
  s->res_[4] = s->Hwp; s->res_[5] = s->Ap;
  if (@{lin}(s->arg, s->res_, s->iw, s->work_, 0)) return 1;
  if (eval_bounds(s, s->p)) return 1;
  memcpy(s->f, s->f0, sizeof(s->f));
  set_bounds(s, s->c0);
  set_sense(s, 1);
  return setup_qp(s);
}

/* w + x, the QP's multipliers and the check of that iterate at p, into out. */
static int finish(corridor_rti *s, const double *p, const double *x, const double *lam, double *out) {
  int i;
  for (i = 0; i < NW; ++i) out[i] = s->w[i] + x[i];
  memcpy(out + NW, lam, NM * sizeof(double));
  s->arg[0] = out; s->arg[1] = p; s->arg[2] = out + NW; s->arg[3] = out + 2 * NW;
  s->res_[0] = out + 2 * NW + NG;
  return @{check}(s->arg, s->res_, s->iw, s->work_, 0);
}

int corridor_rti_feedback(corridor_rti *s, const double *p, double *out) {
  static const double zeros[NW] = {0};
  int i, j, hot;
  if (!s->setup) return 2;
  memcpy(s->f, s->f0, sizeof(s->f));
  if (NG > 0) memcpy(s->c, s->c0, NG * sizeof(double));
  for (j = 0; j < NP; ++j) {
    const double dp = p[j] - s->p[j];
    const double *hj = s->Hwp + (size_t)NW * j;
    if (dp == 0.0) continue;
    for (i = 0; i < NW; ++i) s->f[i] += hj[i] * dp;
    if (NG > 0) {
      const double *aj = s->Ap + (size_t)NG * j;
      for (i = 0; i < NG; ++i) s->c[i] += aj[i] * dp;
    }
  }
  if (eval_bounds(s, p)) return 1;
  set_bounds(s, s->c);
  hot = 1;
  if (update_ldp(UPDATE_v + UPDATE_d, &s->work) < 0) hot = -1;
  if (hot > 0) {
    daqp_solve(&s->res, &s->work);
    s->iterations = s->res.iter;
  }
  if (hot < 0 || s->res.exitflag != EXIT_OPTIMAL) { /* from the empty working set */
    release_qp(s);
    set_sense(s, 0);
    if (setup_qp(s) == 0) {
      daqp_solve(&s->res, &s->work);
      s->iterations += s->res.iter;
    }
    if (!s->setup || s->res.exitflag != EXIT_OPTIMAL) {
      for (i = 0; i < NW; ++i) s->lam[i] = s->lam_w[i];
      for (i = 0; i < NG; ++i) s->lam[NW + i] = s->lam_g[i];
      finish(s, p, zeros, s->lam, out);  /* the guess, checked at p */
      return 1;
    }
  }
  return finish(s, p, s->x, s->lam, out) ? 1 : 0;
}
