  int corridor_hot = corridor_any_hot(d);
  flag = setup_daqp(&d->daqp,&d->work,&(d->res.setup_time));
  if (corridor_hot && flag==EXIT_OVERDETERMINED_INITIAL) {  /* hot set dependent: start cold */
    free_daqp_ldp(&d->work);
    corridor_cold_sense(d);
    corridor_hot = 0;
    d->work.settings = (DAQPSettings*) (&p->settings);
    flag = setup_daqp(&d->daqp,&d->work,&(d->res.setup_time));
  }
  if (flag<0) {  /* setup_daqp frees its workspace on failure, not the LDP */
    free_daqp_ldp(&d->work);
    return 1;
  }
